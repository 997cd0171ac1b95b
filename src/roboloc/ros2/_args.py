"""ROS 2 command-line arguments (``--ros-args ...``) as far as roboloc must read them.

rclpy applies the arguments itself (remappings, ``--params-file``, ``-p``); roboloc only needs to
know the node's name before rclpy starts, to pick that node's section of a parameter file, and
to name the node after the file's filter node when no ``__node`` remapping is given (the peer's
test files are keyed by their node names).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from roboloc.errors import ConfigError

__all__ = ["RosArgs", "read_ros_args"]

_PARAMS_FILE = "--params-file"
_REMAP = ("-r", "--remap")
_PARAM = ("-p", "--param")
_TAKES_VALUE = ("--log-level", "--log-config-file", "--enclave", "-e")


@dataclass(frozen=True)
class RosArgs:
    """What roboloc reads of the ROS arguments.

    Attributes:
        params_files: every ``--params-file``, in order.
        node_name: the ``__node`` (or ``__name``) remapping, if any.
    """

    params_files: tuple[str, ...]
    node_name: str | None


def read_ros_args(args: Sequence[str]) -> RosArgs:
    """Read ``--params-file`` and the node-name remapping out of ROS 2 arguments.

    ``args`` are the arguments after ``--ros-args`` (a further ``--ros-args`` is allowed, ``--``
    ends them).

    Raises:
        ConfigError: an option that takes a value is the last argument.
    """
    files: list[str] = []
    name: str | None = None
    i = 0
    while i < len(args):
        arg = args[i]
        if arg == "--":
            break
        takes_value = arg in (_PARAMS_FILE, *_REMAP, *_PARAM, *_TAKES_VALUE)
        if takes_value and i + 1 >= len(args):
            raise ConfigError(f"The ROS argument '{arg}' needs a value. Got nothing after it.")
        if arg == _PARAMS_FILE:
            files.append(args[i + 1])
        elif arg in _REMAP:
            key, sep, value = args[i + 1].partition(":=")
            if sep and key.rsplit(":", 1)[-1] in ("__node", "__name"):
                name = value
        i += 2 if takes_value else 1
    return RosArgs(params_files=tuple(files), node_name=name)
