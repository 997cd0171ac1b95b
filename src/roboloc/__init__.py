"""roboloc: tells a robot where it is.

Kalman-filter fusion of wheel odometry, IMUs and pose/velocity sources, compatible with the
parameter files of the ROS package robot_localization.
"""

from __future__ import annotations

__all__ = ["__version__"]

__version__ = "0.1.0"
