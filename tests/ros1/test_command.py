"""``roboloc ros1``: argument handling that happens before ROS is touched."""

from __future__ import annotations

from pathlib import Path

import pytest

from roboloc.cli import EXIT_CONFIG, main
from roboloc.commands.ros1 import split_ros_args
from roboloc.errors import ConfigError


def test_split_config_and_remappings() -> None:
    assert split_ros_args(["ekf.yaml", "__name:=ekf", "odom:=/wheel"]) == (
        "ekf.yaml",
        ["__name:=ekf", "odom:=/wheel"],
    )
    assert split_ros_args(["__name:=ekf"]) == (None, ["__name:=ekf"])
    assert split_ros_args([]) == (None, [])


def test_two_config_files_are_refused() -> None:
    with pytest.raises(ConfigError, match="at most one CONFIG"):
        split_ros_args(["a.yaml", "b.yaml"])


def test_bad_config_file_fails_before_ros_starts(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "ekf.yaml"
    path.write_text("frequency: 30\nodom0: /odom\nodom0_confg: [true]\n")
    assert main(["ros1", str(path), "__name:=ekf"]) == EXIT_CONFIG
    assert "Unknown parameter 'odom0_confg'" in capsys.readouterr().err


def test_node_needs_a_config(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["ros1", "--node", "ekf"]) == EXIT_CONFIG
    assert "--node picks a node of a CONFIG file" in capsys.readouterr().err


def test_bad_static_tf(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["ros1", "--static-tf", "1 2 3"]) == EXIT_CONFIG
    assert "--static-tf" in capsys.readouterr().err


def test_remappings_may_follow_an_option(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "ekf.yaml"
    path.write_text("frequency: 30\nodom0: /odom\nodom0_confg: [true]\n")
    # the remapping after --static-tf is taken as a remapping; the bad key is then reported
    code = main(["ros1", str(path), "--static-tf", "0 0 0 0 0 0 a b", "__name:=ekf"])
    assert code == EXIT_CONFIG
    assert "Unknown parameter 'odom0_confg'" in capsys.readouterr().err


def test_other_stray_arguments_are_refused(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        main(["run", "cfg.yaml", "--bag", "x.bag", "stray"])
    assert "unrecognized arguments: stray" in capsys.readouterr().err


@pytest.mark.parametrize("command", ["ros1", "ros2"])
def test_foxglove_options_of_the_live_nodes(
    command: str, capsys: pytest.CaptureFixture[str]
) -> None:
    # a live view stops with its node: no lingering
    assert main([command, "--foxglove", "0", "--foxglove-linger", "3"]) == EXIT_CONFIG
    assert "The '--foxglove-linger' parameter is for runs over a log" in capsys.readouterr().err
    # the navsat node has no estimate to show
    assert main([command, "--foxglove", "0", "navsat"]) == EXIT_CONFIG
    err = capsys.readouterr().err
    why = {"ros1": "has no estimate to show", "ros2": "not of the navsat node"}[command]
    assert "--foxglove" in err and why in err, err
    assert main([command, "--foxglove", "not-a-port"]) == EXIT_CONFIG
    assert "not-a-port" in capsys.readouterr().err
