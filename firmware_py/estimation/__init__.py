"""State estimation: the navigation EKF and its health check."""

from firmware_py.estimation.ekf import NavEkf
from firmware_py.estimation.health import EkfHealth

__all__ = ["EkfHealth", "NavEkf"]
