"""Localization service: EKF on wheel odometry and laser line features (paper §III-E)."""
