"""Strapdown inertial navigation: Earth model and the NED mechanisation."""
