"""Trajectory readers: TUM, CSV (roboloc, named columns, EuRoC), KITTI and ROS log topics."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag1 import Writer
from rosbags.typesys import Stores, get_typestore

from roboloc.core.state import Gaussian
from roboloc.errors import DataError
from roboloc.eval import read_trajectory
from roboloc.frames import matrix_from_rpy, quaternion_from_rpy, rpy_from_quaternion
from roboloc.io import write_estimates, write_records
from roboloc.sensing.messages import TransformMsg
from tests._records import odom_msg, pose_msg


def _estimates(n: int = 5) -> list[Gaussian]:
    out = []
    for k in range(n):
        x = np.zeros(15)
        x[:6] = [k * 1.0, 2.0 * k, 0.5, 0.0, 0.0, 0.1 * k]
        P = np.diag(np.arange(1.0, 16.0) * 0.01)
        P[0, 1] = P[1, 0] = 0.001
        out.append(Gaussian(100.0 + 0.1 * k, x, P))
    return out


def test_tum_and_csv_written_by_roboloc(tmp_path: Path) -> None:
    estimates = _estimates()
    for suffix in (".tum", ".csv"):
        path = tmp_path / f"est{suffix}"
        write_estimates(path, estimates, world_frame="map", base_link_frame="base_link")
        traj = read_trajectory(path)
        np.testing.assert_allclose(traj.stamps, [e.stamp for e in estimates])
        np.testing.assert_allclose(traj.positions[3], [3.0, 6.0, 0.5])
        assert rpy_from_quaternion(traj.q_xyzw[4])[2] == pytest.approx(0.4)
        if suffix == ".csv":
            assert traj.covariance is not None
            assert traj.covariance[0, 5, 5] == pytest.approx(0.06)  # var_yaw
            assert traj.covariance[0, 0, 1] == 0.0  # the CSV holds only the diagonal
        else:
            assert traj.covariance is None


def test_log_with_covariance(tmp_path: Path) -> None:
    path = tmp_path / "est.bag"
    write_estimates(path, _estimates(), world_frame="map", base_link_frame="base_link")
    traj = read_trajectory(path, topic="/odometry/filtered")
    assert traj.covariance is not None and traj.covariance[0, 0, 1] == pytest.approx(0.001)
    # the same poses from /tf
    tf = read_trajectory(path, topic="/tf", parent_frame="map", child_frame="base_link")
    np.testing.assert_allclose(tf.positions, traj.positions)
    assert tf.covariance is None
    with pytest.raises(DataError, match=r"give the parent and the child frame"):
        read_trajectory(path, topic="/tf")
    with pytest.raises(DataError, match=r"Topic '/nope' is not in"):
        read_trajectory(path, topic="/nope")
    with pytest.raises(DataError, match=r"no poses"):
        read_trajectory(path, topic="/tf", parent_frame="map", child_frame="other")


def test_log_topics_of_each_type(tmp_path: Path) -> None:
    path = tmp_path / "mixed.mcap"
    ns = 1_000_000_000
    tf = TransformMsg(5 * ns, "odom", "base_link", np.array([1.0, 0, 0]),
                      np.array([0, 0, 0, 1.0]), static=False)  # fmt: skip
    write_records(
        path,
        [
            ("/odom", 5 * ns, odom_msg(5 * ns, (1.0, 2.0, 0.0))),
            ("/pose", 5 * ns, pose_msg(5 * ns, (3.0, 4.0, 0.0), covariance=0.5)),
            ("/odom", 6 * ns, odom_msg(6 * ns, (1.5, 2.0, 0.0))),
            ("/tf", 5 * ns, [tf]),
        ],
    )
    odom = read_trajectory(path, topic="/odom")
    assert len(odom) == 2 and odom.positions[1, 0] == 1.5
    pose = read_trajectory(path, topic="/pose")
    assert pose.covariance is not None and pose.covariance[0, 0, 0] == 0.5
    with pytest.raises(DataError, match=r"name the topic to evaluate; pose topics .* /odom"):
        read_trajectory(path)


def test_pose_stamped_topic(tmp_path: Path) -> None:
    store = get_typestore(Stores.ROS1_NOETIC)
    types = store.types
    path = tmp_path / "ps.bag"
    with Writer(path) as writer:
        conn = writer.add_connection("/truth", "geometry_msgs/msg/PoseStamped", typestore=store)
        for k in range(3):
            msg = types["geometry_msgs/msg/PoseStamped"](
                header=types["std_msgs/msg/Header"](
                    seq=k, stamp=types["builtin_interfaces/msg/Time"](sec=10 + k, nanosec=5),
                    frame_id="map",
                ),
                pose=types["geometry_msgs/msg/Pose"](
                    position=types["geometry_msgs/msg/Point"](x=float(k), y=0.0, z=0.0),
                    orientation=types["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
                ),
            )  # fmt: skip
            writer.write(conn, (10 + k) * 1_000_000_000, store.serialize_ros1(msg, conn.msgtype))
    traj = read_trajectory(path)  # the only pose topic
    np.testing.assert_allclose(traj.stamps, [10.000000005, 11.000000005, 12.000000005])
    np.testing.assert_allclose(traj.positions[:, 0], [0.0, 1.0, 2.0])


def test_named_column_csv(tmp_path: Path) -> None:
    path = tmp_path / "gt.csv"
    path.write_text("time,x,y,theta\n0.0,1,2,0.5\n0.1,1.1,2,0.6\n")
    traj = read_trajectory(path)
    assert rpy_from_quaternion(traj.q_xyzw[1])[2] == pytest.approx(0.6)
    assert traj.positions[0, 2] == 0.0
    bad = tmp_path / "bad.csv"
    bad.write_text("when,x\n0,1\n")
    with pytest.raises(DataError, match=r"needs a time column"):
        read_trajectory(bad)
    short = tmp_path / "short.csv"
    short.write_text("t,x,y\n0,1,2\n1,2\n")
    with pytest.raises(DataError, match=r"line 3: expected 3 values"):
        read_trajectory(short)
    text = tmp_path / "text.csv"
    text.write_text("t,x,y\n0,one,2\n")
    with pytest.raises(DataError, match=r"line 2"):
        read_trajectory(text)


def test_euroc_ground_truth(tmp_path: Path) -> None:
    path = tmp_path / "data.csv"
    q = quaternion_from_rpy(0.0, 0.0, 1.0)  # x y z w
    header = ("#timestamp [ns], p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [],"
              " q_RS_y [], q_RS_z [], v_RS_R_x [m s^-1]")  # fmt: skip
    row = f"1403636579758555392,4.6,-1.8,0.78,{q[3]},{q[0]},{q[1]},{q[2]},0.1"
    path.write_text(header + "\n" + row + "\n")
    traj = read_trajectory(path)
    assert traj.stamps[0] == pytest.approx(1403636579.758555392)
    assert rpy_from_quaternion(traj.q_xyzw[0])[2] == pytest.approx(1.0)
    np.testing.assert_allclose(traj.positions[0], [4.6, -1.8, 0.78])


def test_kitti_with_and_without_times(tmp_path: Path) -> None:
    path = tmp_path / "poses.txt"
    lines = []
    for k in range(3):
        R = matrix_from_rpy(0.0, 0.0, 0.2 * k)
        M = np.hstack([R, np.array([[k], [0.0], [1.0]])])
        lines.append(" ".join(f"{v:.12e}" for v in M.ravel()))
    path.write_text("\n".join(lines) + "\n")
    traj = read_trajectory(path)
    np.testing.assert_array_equal(traj.stamps, [0.0, 1.0, 2.0])
    assert rpy_from_quaternion(traj.q_xyzw[2])[2] == pytest.approx(0.4)
    times = tmp_path / "times.txt"
    times.write_text("0.0\n0.1\n0.2\n")
    assert read_trajectory(path, fmt="kitti", kitti_times=times).stamps[2] == pytest.approx(0.2)
    times.write_text("0.0\n0.1\n")
    with pytest.raises(DataError, match=r"2 times but .* 3 poses"):
        read_trajectory(path, kitti_times=times)
    broken = tmp_path / "broken.txt"
    broken.write_text(lines[0] + "\n1 2 3 4 5 6 7 8 9 10 11\n")
    with pytest.raises(DataError, match=r"line 2: a KITTI pose is 12 numbers"):
        read_trajectory(broken, fmt="kitti")


def test_missing_and_unknown(tmp_path: Path) -> None:
    with pytest.raises(DataError, match=r"does not exist"):
        read_trajectory(tmp_path / "none.tum")
    path = tmp_path / "x.tum"
    path.write_text("0 1 2 3 0 0 0 1\n")
    with pytest.raises(DataError, match=r"format must be one of"):
        read_trajectory(path, fmt="ply")  # type: ignore[arg-type]
    empty = tmp_path / "empty.tum"
    empty.write_text("# nothing\n")
    with pytest.raises(DataError, match=r"no poses"):
        read_trajectory(empty)
    assert math.isfinite(read_trajectory(path).stamps[0])


def test_positions_only_references(tmp_path: Path) -> None:
    from roboloc.eval.readers import POSITIONS_ONLY

    rows = "0.0 1 2 0 0 0 0 1\n0.1 1.1 2 0 0 0 0 1\n"
    marked = tmp_path / "truth.tum"
    marked.write_text(f"# a header\n{POSITIONS_ONLY}\n{rows}")
    assert read_trajectory(marked).orientation is False
    late = tmp_path / "late.tum"  # the marker counts only before the first pose
    late.write_text(f"{rows}{POSITIONS_ONLY}\n")
    assert read_trajectory(late).orientation is True
    plain = tmp_path / "plain.tum"
    plain.write_text(rows)
    assert read_trajectory(plain).orientation is True
    xy = tmp_path / "xy.csv"
    xy.write_text("t,x,y\n0,1,2\n1,2,2\n")
    assert read_trajectory(xy).orientation is False
    with_yaw = tmp_path / "yaw.csv"
    with_yaw.write_text("t,x,y,yaw\n0,1,2,0\n1,2,2,0\n")
    assert read_trajectory(with_yaw).orientation is True
