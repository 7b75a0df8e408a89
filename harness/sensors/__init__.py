"""Sensor models: the IMU (Savage's eq. 1-2 error model) and the GNSS receiver."""
