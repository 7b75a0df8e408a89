"""Open flight co-simulation harness for inertial navigation."""
__version__ = "0.1.0"
