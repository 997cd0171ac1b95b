"""The shipped ROS 2 launch file: valid Python that starts ``roboloc ros2`` with the params file."""

from __future__ import annotations

import ast

from ._ros2 import REPO

LAUNCH = REPO / "launch" / "roboloc_ekf.launch.py"


def _strings(tree: ast.AST) -> list[str]:
    return [
        n.value for n in ast.walk(tree) if isinstance(n, ast.Constant) and isinstance(n.value, str)
    ]


def test_launch_file_runs_roboloc_ros2() -> None:
    tree = ast.parse(LAUNCH.read_text(), filename=str(LAUNCH))
    functions = {n.name for n in tree.body if isinstance(n, ast.FunctionDef)}
    assert "generate_launch_description" in functions  # what ros2 launch calls
    strings = _strings(tree)
    command = strings[strings.index("roboloc") : strings.index("roboloc") + 4]
    assert command == ["roboloc", "ros2", "--ros-args", "--params-file"]
    assert {"params_file", "node_name", "use_sim_time", "__node:="} <= set(strings)
