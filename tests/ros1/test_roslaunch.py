"""The shipped ROS package ``ros/roboloc``: its launchers, ``rosrun`` and ``roslaunch``.

The unit tests run the launchers (``ekf_localization_node``, ``ukf_localization_node``,
``navsat_transform_node``) against a stand-in ``roboloc`` that records its arguments: which
roboloc they find (PATH first, then the repository's ``.venv``), that they forward every argument
and what they say when there is none.

The integration test runs the peer's own ``noetic_test_ekf_localization_node_bag2.test`` with
``roslaunch``, rewritten in tmp_path only where it must be: the filter node's ``pkg`` becomes
``roboloc`` (its ``type`` stays ``ekf_localization_node``), the bag path is the real one (played
at ``-r 2``), and the peer's ``<test>`` element is dropped (its test binary is not here).  The
master is a private ``rosmaster --core`` on a free loopback port; a probe process records
``/odometry/filtered``.  roslaunch is started in its own session and stopped by its process
group; the nodes it starts (each in a session of its own) are stopped by their PIDs.
"""

from __future__ import annotations

import contextlib
import functools
import json
import os
import shutil
import signal
import stat
import subprocess
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from ._ros import Processes, master_call, missing_ros, python, ros_master, wait_for

REPO = Path(__file__).resolve().parents[2]
ROS_DIR = REPO / "ros"
PACKAGE = ROS_DIR / "roboloc"
EXECUTABLES = {
    "ekf_localization_node": ["ros1"],
    "ukf_localization_node": ["ros1", "_filter_type:=ukf"],
    "navsat_transform_node": ["ros1", "navsat"],
}
BAG2_TEST = "noetic_test_ekf_localization_node_bag2.test"
PEER_BAG = "$(find robot_localization)/test/test2.bag"
NODE = "test_ekf_localization_node_bag2_ekf"
EXPECTED = (1.0206, 3.4292, 0.7419)
TOLERANCE = 0.1383
PROBE = Path(__file__).with_name("_odometry_probe.py")
PROBE_NODE = "/roboloc_odometry_probe"
SYSTEM_PATH = "/usr/bin:/bin"

# a stand-in roboloc: writes its arguments, one a line, to $ARGS_FILE
FAKE_ROBOLOC = '#!/bin/sh\nfor a in "$@"; do printf "%s\\n" "$a"; done > "$ARGS_FILE"\n'
ARGS = ["__name:=ekf_se", "__log:=/tmp/ekf se.log", "odometry/filtered:=odom", "my config.yaml"]


def _fake_roboloc(directory: Path) -> Path:
    directory.mkdir(parents=True, exist_ok=True)
    fake = directory / "roboloc"
    fake.write_text(FAKE_ROBOLOC)
    fake.chmod(0o755)
    return fake


def _run_launcher(
    executable: Path, path: str, args_file: Path, *args: str
) -> subprocess.CompletedProcess[str]:
    env = {"PATH": path, "ARGS_FILE": str(args_file), "HOME": str(args_file.parent)}
    return subprocess.run(
        [str(executable), *args], env=env, capture_output=True, text=True, timeout=30, check=False
    )


def _copy_package(root: Path) -> Path:
    """The package at ``root/ros/roboloc``, as in a checkout whose root is ``root``."""
    copy = root / "ros" / "roboloc"
    shutil.copytree(PACKAGE, copy)
    return copy


@pytest.fixture
def system_path() -> str:
    if shutil.which("roboloc", path=SYSTEM_PATH) is not None:
        pytest.skip(f"a roboloc is installed in {SYSTEM_PATH}; the launchers would prefer it")
    return SYSTEM_PATH


def test_package_is_a_ros_package_with_executable_nodes() -> None:
    root = ET.parse(PACKAGE / "package.xml").getroot()
    assert root.tag == "package" and root.get("format") == "2"
    for field in ("name", "version", "description", "maintainer", "license"):
        assert (root.findtext(field) or "").strip(), field
    assert root.findtext("name") == "roboloc"
    for name in EXECUTABLES:
        mode = (PACKAGE / name).stat().st_mode
        assert mode & stat.S_IXUSR and mode & stat.S_IXOTH, f"{name} is not executable"


@pytest.mark.parametrize("name", sorted(EXECUTABLES))
def test_launcher_runs_roboloc_on_path_with_every_argument(
    name: str, system_path: str, tmp_path: Path
) -> None:
    fake = _fake_roboloc(tmp_path / "bin")
    args_file = tmp_path / "args.txt"
    done = _run_launcher(PACKAGE / name, f"{fake.parent}:{system_path}", args_file, *ARGS)
    assert done.returncode == 0, done.stderr
    assert args_file.read_text().splitlines() == [*EXECUTABLES[name], *ARGS]


def test_launcher_through_a_symlink_finds_its_package(system_path: str, tmp_path: Path) -> None:
    package = _copy_package(tmp_path / "checkout")
    _fake_roboloc(tmp_path / "checkout" / ".venv" / "bin")
    link = tmp_path / "elsewhere" / "ekf"
    link.parent.mkdir()
    link.symlink_to(package / "ekf_localization_node")
    args_file = tmp_path / "args.txt"
    done = _run_launcher(link, system_path, args_file, "__name:=ekf")
    assert done.returncode == 0, done.stderr
    assert args_file.read_text().splitlines() == ["ros1", "__name:=ekf"]


def test_launcher_falls_back_to_the_checkout_venv(system_path: str, tmp_path: Path) -> None:
    package = _copy_package(tmp_path / "checkout")
    _fake_roboloc(tmp_path / "checkout" / ".venv" / "bin")
    args_file = tmp_path / "args.txt"
    done = _run_launcher(package / "navsat_transform_node", system_path, args_file, *ARGS)
    assert done.returncode == 0, done.stderr
    assert args_file.read_text().splitlines() == ["ros1", "navsat", *ARGS]


def test_launcher_prefers_path_over_the_checkout_venv(system_path: str, tmp_path: Path) -> None:
    package = _copy_package(tmp_path / "checkout")
    venv_fake = _fake_roboloc(tmp_path / "checkout" / ".venv" / "bin")
    venv_fake.write_text("#!/bin/sh\necho 'the venv roboloc ran' >&2\nexit 3\n")
    path_fake = _fake_roboloc(tmp_path / "bin")
    args_file = tmp_path / "args.txt"
    done = _run_launcher(
        package / "ekf_localization_node", f"{path_fake.parent}:{system_path}", args_file, "x"
    )
    assert done.returncode == 0, done.stderr
    assert args_file.read_text().splitlines() == ["ros1", "x"]


@pytest.mark.parametrize("name", sorted(EXECUTABLES))
def test_launcher_without_roboloc_says_so_in_one_line(
    name: str, system_path: str, tmp_path: Path
) -> None:
    package = _copy_package(tmp_path / "checkout")
    args_file = tmp_path / "args.txt"
    done = _run_launcher(package / name, system_path, args_file, "__name:=x")
    assert done.returncode == 127
    assert not args_file.exists()
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1, done.stderr
    assert lines[0].startswith(f"{name}: roboloc not found")
    assert f"{tmp_path / 'checkout'}/.venv/bin/roboloc" in lines[0]


def test_rosrun_finds_the_package(tmp_path: Path) -> None:
    if shutil.which("rosrun") is None:
        pytest.skip("rosrun is not installed (Debian: apt-get install rosbash)")
    env = dict(os.environ, ROS_PACKAGE_PATH=str(ROS_DIR), ROS_HOME=str(tmp_path))
    env["PATH"] = f"{Path(python()).parent}:{env.get('PATH', SYSTEM_PATH)}"
    done = subprocess.run(
        ["rosrun", "roboloc", "ekf_localization_node", "--help"],
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert done.returncode == 0, done.stdout + done.stderr
    assert "usage: roboloc ros1" in done.stdout


# --- roslaunch with the peer's bag2 launch file ----------------------------------------------


def _rewrite_peer_launch_file(source: Path, bag: Path, target: Path) -> Path:
    """The peer's .test with the filter from ``pkg="roboloc"``, the real bag and no <test>."""
    tree = ET.parse(source)
    root = tree.getroot()
    filters = [n for n in root.iter("node") if n.get("type") == "ekf_localization_node"]
    players = [n for n in root.iter("node") if n.get("pkg") == "rosbag"]
    tests = root.findall("test")
    assert len(filters) == 1 and len(players) == 1 and len(tests) == 1, "the peer's file changed"
    assert filters[0].get("pkg") == "robot_localization"
    filters[0].set("pkg", "roboloc")
    args = players[0].get("args", "")
    assert PEER_BAG in args, args
    players[0].set("args", f"{args.replace(PEER_BAG, str(bag))} -r 2")
    for test in tests:
        root.remove(test)
    tree.write(target, encoding="unicode")
    return target


def _children(pid: int) -> dict[int, str]:
    """The live child processes of ``pid`` (read from /proc): PID -> command line."""
    found: dict[int, str] = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        with contextlib.suppress(OSError):
            fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            if int(fields[1]) == pid:
                cmdline = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode()
                found[int(entry.name)] = cmdline.strip()
    return found


def _stop_launch(procs: Processes, launch: subprocess.Popen[bytes], kids: dict[int, str]) -> None:
    """Stop roslaunch by its process group, then whatever it started that is still alive."""
    kids.update(_children(launch.pid))
    if launch.poll() is None:
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
            with contextlib.suppress(ProcessLookupError):
                os.killpg(launch.pid, sig)
            with contextlib.suppress(subprocess.TimeoutExpired):
                launch.wait(timeout=20.0 if sig == signal.SIGINT else 5.0)
            if launch.poll() is not None:
                break
    for pid in kids:
        # roslaunch starts each node as the leader of its own session: the group is the PID
        for sig in (signal.SIGTERM, signal.SIGKILL):
            if not _group_leader(pid):
                break
            with contextlib.suppress(ProcessLookupError):
                os.killpg(pid, sig)
            with contextlib.suppress(TimeoutError):
                wait_for(f"PID {pid} to end", functools.partial(_ended, pid), timeout=5.0)


def _ended(pid: int) -> bool:
    return not _group_leader(pid)


def _group_leader(pid: int) -> bool:
    """Whether ``pid`` is alive and leads its process group (as the nodes roslaunch starts)."""
    try:
        return os.getpgid(pid) == pid
    except ProcessLookupError:
        return False


def _node_logs(home: Path) -> str:
    logs = sorted((home / "log").rglob(f"{NODE}*.log"))
    return "\n".join(f"--- {p.name} ---\n{p.read_text(errors='replace')}" for p in logs)


def _probe_subscribed(uri: str) -> bool:
    _, subscribers, _ = master_call(uri, "getSystemState")
    return PROBE_NODE in dict(subscribers).get("/odometry/filtered", [])


@pytest.mark.integration
def test_roslaunch_runs_the_peer_bag2_launch_file(peer_data: Path, tmp_path: Path) -> None:
    reason = missing_ros()
    if reason is None and shutil.which("roslaunch") is None:
        reason = "roslaunch is not installed (Debian: apt-get install python3-roslaunch)"
    if reason is not None:
        pytest.skip(reason)
    launch_file = _rewrite_peer_launch_file(
        peer_data / "config" / BAG2_TEST, peer_data / "test2.bag", tmp_path / "bag2.launch"
    )
    kids: dict[int, str] = {}
    with ros_master(tmp_path) as (procs, uri):
        procs.env["ROS_PACKAGE_PATH"] = os.pathsep.join(
            p for p in (str(ROS_DIR), procs.env.get("ROS_PACKAGE_PATH", "")) if p
        )
        home = Path(procs.env["ROS_HOME"])
        probe = procs.start("probe", [python(), str(PROBE), str(tmp_path)])
        launch = procs.start("roslaunch", ["roslaunch", str(launch_file)])
        try:
            wait_for("the probe's subscription", lambda: _probe_subscribed(uri), timeout=30.0)
            # the node's executable is a shell script that execs roboloc: wait until it has
            # (under load the script itself can be seen first)
            wait_for(
                f"roslaunch to start /{NODE}",
                lambda: any(
                    NODE in c and "roboloc ros1" in c for c in _children(launch.pid).values()
                ),
                timeout=30.0,
            )
            kids.update(_children(launch.pid))
            # rosbag play is required="true": roslaunch ends when the bag has been played
            code = launch.wait(timeout=120.0)
            (tmp_path / "done").write_text("done")
            probe.wait(timeout=30.0)
        except (TimeoutError, subprocess.TimeoutExpired) as err:
            raise AssertionError(
                f"{err}\n--- roslaunch ---\n{procs.log('roslaunch')}\n{_node_logs(home)}"
                f"\n--- probe ---\n{procs.log('probe')}"
            ) from err
        finally:
            _stop_launch(procs, launch, kids)
        report = f"--- roslaunch ---\n{procs.log('roslaunch')}\n{_node_logs(home)}"
        assert code == 0, report
        assert probe.returncode == 0, procs.log("probe")
    result = json.loads((tmp_path / "odometry.json").read_text())

    # roslaunch found ekf_localization_node in ros/roboloc, which ran `roboloc ros1` with
    # roslaunch's __name:= and __log:= arguments
    node_cmdlines = [c for c in kids.values() if f"__name:={NODE}" in c]
    assert len(node_cmdlines) == 1, kids
    assert "roboloc ros1 __name:=" in node_cmdlines[0] and "__log:=" in node_cmdlines[0]
    assert result["publishers"] == [f"/{NODE}"], result
    # the peer's pass criterion: the last /odometry/filtered of the bag
    last = result["last"]
    assert last is not None and result["count"] > 100, report
    assert (last["frame_id"], last["child_frame_id"]) == ("odom", "base_link")
    distance = float(np.linalg.norm(np.array(last["position"]) - np.array(EXPECTED)))
    assert distance < TOLERANCE, f"final position {last['position']} is {distance:.4f} m away"
