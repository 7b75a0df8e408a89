"""The loosely coupled INS/GNSS error-state Kalman filter."""
