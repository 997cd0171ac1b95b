"""The live ROS 1 nodes (rospy): ``roboloc ros1 [CONFIG]``, a drop-in for ekf_localization_node,
and ``roboloc ros1 navsat [CONFIG]``, a drop-in for navsat_transform_node.

Glue only: rospy messages become roboloc records (:func:`roboloc.io.to_record`), a
:class:`roboloc.localize.live.LiveLocalizer` (the offline runner's Localizer with the peer's
services) fuses them, and the estimates go out as nav_msgs/Odometry and TF; the navsat node drives a
:class:`roboloc.sensing.navsat.NavSatTransform`, the offline chain's class.  Importing this package
needs nothing; :func:`run_node` and :func:`run_navsat_node` import rospy, tf2_ros and the message
packages (Debian's ``python3-rospy`` and friends, see docs/ros1.md).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

from roboloc.config import FilterConfig
from roboloc.errors import ConfigError
from roboloc.localize.live import DEFAULT_REORDER_WINDOW, LiveView
from roboloc.localize.runner import StaticTf

__all__ = ["run_navsat_node", "run_node"]

_MISSING = (
    "The ROS 1 node needs rospy, tf2_ros and the ROS message packages ({err}). On "
    "Debian: apt-get install python3-rospy python3-tf2-ros python3-nav-msgs "
    "python3-sensor-msgs python3-geometry-msgs python3-diagnostic-msgs python3-std-srvs, "
    "and make the virtual environment with --system-site-packages (docs/ros1.md)."
)


def run_node(
    *,
    config_path: str | None = None,
    node: str | None = None,
    static_transforms: Sequence[StaticTf] = (),
    ros_args: Sequence[str] = (),
    reorder_window: float = DEFAULT_REORDER_WINDOW,
    open_view: Callable[[FilterConfig], LiveView] | None = None,
) -> int:
    """Run the live node until ROS shuts it down (see :func:`roboloc.ros1.node.run_node`).

    Raises:
        ConfigError: rospy or a message package is not installed, or a parameter is invalid.
    """
    try:
        from roboloc.ros1.node import run_node as run
    except ImportError as err:
        raise ConfigError(_MISSING.format(err=err)) from err
    return run(
        config_path=config_path,
        node=node,
        static_transforms=static_transforms,
        ros_args=ros_args,
        reorder_window=reorder_window,
        open_view=open_view,
    )


def run_navsat_node(
    *,
    config_path: str | None = None,
    node: str | None = None,
    static_transforms: Sequence[StaticTf] = (),
    ros_args: Sequence[str] = (),
) -> int:
    """Run the navsat node until ROS shuts it down (see
    :func:`roboloc.ros1.navsat_node.run_navsat_node`).

    Raises:
        ConfigError: rospy or a message package is not installed, or a parameter is invalid.
    """
    try:
        from roboloc.ros1.navsat_node import run_navsat_node as run
    except ImportError as err:
        raise ConfigError(_MISSING.format(err=err)) from err
    return run(
        config_path=config_path, node=node, static_transforms=static_transforms, ros_args=ros_args
    )
