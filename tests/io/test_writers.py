"""Writing estimates (TUM, CSV, bag, MCAP) and logs: round trips, atomicity, every error."""

from __future__ import annotations

import math
import re
from fractions import Fraction
from pathlib import Path
from typing import TypedDict

import numpy as np
import pytest

import roboloc.io.writers as writers
from roboloc.core.state import STATE_NAMES, STATE_SIZE, Gaussian
from roboloc.errors import DataError
from roboloc.frames import quaternion_from_rpy
from roboloc.io import EstimateWriter, open_log, read_tum, write_estimates, write_records
from roboloc.sensing.messages import OdometryMsg, PoseMsg, PoseWithCovariance, TransformMsg


class _Frames(TypedDict):
    world_frame: str
    base_link_frame: str


FRAMES: _Frames = {"world_frame": "odom", "base_link_frame": "base_link"}


def _estimates(n: int = 12, seed: int = 3) -> list[Gaussian]:
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n):
        A = rng.normal(size=(STATE_SIZE, STATE_SIZE))
        x = rng.normal(size=STATE_SIZE) * 10.0
        x[3:6] = rng.uniform(-1.5, 1.5, size=3)
        out.append(
            Gaussian(stamp=1_432_235_498.0 + 0.0333 * k, x=x, P=A @ A.T + np.eye(STATE_SIZE))
        )
    return out


def _q(g: Gaussian) -> np.ndarray:
    return quaternion_from_rpy(float(g.x[3]), float(g.x[4]), float(g.x[5]))


def _leftovers(directory: Path) -> list[str]:
    return sorted(p.name for p in directory.iterdir())


# ---------------------------------------------------------------------------------------------
# TUM and CSV


def test_tum_round_trip(tmp_path: Path) -> None:
    estimates = _estimates()
    path = tmp_path / "out.tum"
    write_estimates(path, estimates, **FRAMES)
    times, poses = read_tum(path)
    np.testing.assert_array_equal(times, [g.stamp for g in estimates])
    np.testing.assert_array_equal(poses[:, :3], [g.x[:3] for g in estimates])
    np.testing.assert_array_equal(poses[:, 3:], [_q(g) for g in estimates])
    lines = path.read_text().splitlines()
    assert lines[0].startswith("#")
    assert re.fullmatch(r"1432235498\.0332999\d\d( \S+){7}", lines[2])
    # the way evo reads TUM files
    table = np.loadtxt(path, comments="#")
    assert table.shape == (len(estimates), 8)


def test_csv_columns(tmp_path: Path) -> None:
    estimates = _estimates(5)
    path = tmp_path / "out.csv"
    write_estimates(path, estimates, **FRAMES)
    header, *rows = path.read_text().splitlines()
    assert header.split(",") == ["t", *STATE_NAMES, *(f"var_{n}" for n in STATE_NAMES)]
    assert header.startswith("t,x,y,z,roll,pitch,yaw,vx,") and header.endswith(",var_az")
    assert len(rows) == 5
    table = np.loadtxt(path, delimiter=",", skiprows=1)
    np.testing.assert_array_equal(table[:, 0], [g.stamp for g in estimates])
    np.testing.assert_array_equal(table[:, 1:16], [g.x for g in estimates])
    np.testing.assert_array_equal(table[:, 16:], [np.diag(g.P) for g in estimates])


def test_empty_trajectory(tmp_path: Path) -> None:
    path = tmp_path / "empty.tum"
    write_estimates(path, [], **FRAMES)
    times, poses = read_tum(path)
    assert times.shape == (0,) and poses.shape == (0, 7)


def test_empty_csv_names_the_peer_variables(tmp_path: Path) -> None:
    path = tmp_path / "empty.csv"
    write_estimates(path, [], **FRAMES)
    header = ",".join(["t", *STATE_NAMES, *(f"var_{n}" for n in STATE_NAMES)])
    assert path.read_text(encoding="utf-8") == header + "\n"


# ---------------------------------------------------------------------------------------------
# bag and MCAP


@pytest.mark.parametrize("name", ["out.bag", "out.mcap"])
def test_log_round_trip(tmp_path: Path, name: str) -> None:
    estimates = _estimates()
    path = tmp_path / name
    write_estimates(path, estimates, world_frame="map", base_link_frame="base_footprint")
    assert path.is_file()
    assert _leftovers(tmp_path) == [name]
    with open_log(path) as log:
        assert {n: (i.msgtype, i.count) for n, i in log.topics.items()} == {
            "/odometry/filtered": ("nav_msgs/msg/Odometry", len(estimates)),
            "/tf": ("tf2_msgs/msg/TFMessage", len(estimates)),
        }
        items = list(log.messages(["/odometry/filtered"]))
    odometry = [(ns, r) for t, ns, r in items if t == "/odometry/filtered"]
    tf = [r for t, _, r in items if t == "/tf"]
    assert len(odometry) == len(tf) == len(estimates)
    for g, (log_ns, odom), transforms in zip(estimates, odometry, tf, strict=True):
        assert isinstance(odom, OdometryMsg)
        assert odom.stamp_ns == log_ns == round(Fraction(g.stamp) * 10**9)
        assert (odom.frame_id, odom.child_frame_id) == ("map", "base_footprint")
        np.testing.assert_array_equal(odom.pose.position, g.x[0:3])
        np.testing.assert_array_equal(odom.pose.q_xyzw, _q(g))
        np.testing.assert_array_equal(odom.pose.covariance, g.P[0:6, 0:6])
        np.testing.assert_array_equal(odom.twist.linear, g.x[6:9])
        np.testing.assert_array_equal(odom.twist.angular, g.x[9:12])
        np.testing.assert_array_equal(odom.twist.covariance, g.P[6:12, 6:12])
        assert isinstance(transforms, list) and len(transforms) == 1
        transform = transforms[0]
        assert isinstance(transform, TransformMsg)
        assert (transform.parent_frame, transform.child_frame) == ("map", "base_footprint")
        assert transform.stamp_ns == odom.stamp_ns and not transform.static
        np.testing.assert_array_equal(transform.translation, g.x[0:3])
        np.testing.assert_array_equal(transform.q_xyzw, _q(g))


@pytest.mark.parametrize(
    ("stamp", "ns"),
    [
        (0.3, 300_000_000),
        (1.9999999999, 2_000_000_000),
        (1_432_235_498.5, 1_432_235_498_500_000_000),
        (1_432_235_498.025043042, 1_432_235_498_025_043_042),
    ],
)
def test_stamps_round_to_the_nearest_nanosecond(tmp_path: Path, stamp: float, ns: int) -> None:
    path = tmp_path / "out.bag"
    estimate = Gaussian(stamp=stamp, x=np.zeros(STATE_SIZE), P=np.eye(STATE_SIZE))
    write_estimates(path, [estimate], **FRAMES)
    with open_log(path) as log:
        records = [r for t, _, r in log.messages(["/odometry/filtered"]) if t != "/tf"]
    assert isinstance(records[0], OdometryMsg)
    # exactly the nanosecond nearest to the float; that float is within 120 ns of the decimal
    assert records[0].stamp_ns == round(Fraction(stamp) * 10**9)
    assert abs(records[0].stamp_ns - ns) <= (120 if stamp > 1e9 else 0)


def test_rewrite_replaces_the_file(tmp_path: Path) -> None:
    path = tmp_path / "out.mcap"
    write_estimates(path, _estimates(4), **FRAMES)
    write_estimates(path, _estimates(2), **FRAMES)
    with open_log(path) as log:
        assert log.topics["/odometry/filtered"].count == 2
    assert _leftovers(tmp_path) == ["out.mcap"]


# ---------------------------------------------------------------------------------------------
# all or nothing


def test_failed_text_write_keeps_the_old_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = tmp_path / "out.tum"
    path.write_text("old\n")
    calls = 0

    def failing_number(value: float) -> str:
        nonlocal calls
        calls += 1
        if calls > 20:
            raise OSError("No space left on device")
        return repr(float(value))

    monkeypatch.setattr(writers, "_number", failing_number)
    with pytest.raises(DataError, match=r"Cannot write .*out\.tum: No space left on device"):
        write_estimates(path, _estimates(), **FRAMES)
    assert path.read_text() == "old\n"
    assert _leftovers(tmp_path) == ["out.tum"]


@pytest.mark.parametrize("name", ["out.bag", "out.mcap", "out.db3", "outdir"])
def test_failed_log_write_leaves_nothing(tmp_path: Path, name: str) -> None:
    good = PoseMsg(
        stamp_ns=1,
        frame_id="map",
        pose=PoseWithCovariance(
            position=np.zeros(3), q_xyzw=np.array([0.0, 0.0, 0.0, 1.0]), covariance=np.eye(6)
        ),
    )
    items: list[tuple[str, int, object]] = [
        ("/pose", 1, good),
        ("/pose", 2, good),
        ("/pose", 3, "oops"),
    ]
    with pytest.raises(
        DataError, match=r"Message 2 on '/pose' cannot be written: str is not a record"
    ):
        write_records(tmp_path / name, items)
    assert _leftovers(tmp_path) == []


# ---------------------------------------------------------------------------------------------
# errors


def test_unknown_extension(tmp_path: Path) -> None:
    expected = "unsupported extension '.txt'; supported are .tum, .csv, .bag, .mcap."
    with pytest.raises(DataError, match=re.escape(expected)):
        write_estimates(tmp_path / "out.txt", _estimates(1), **FRAMES)
    assert _leftovers(tmp_path) == []


def test_positions_only_marks_a_tum_file_and_nothing_else(tmp_path: Path) -> None:
    from roboloc.eval import read_trajectory
    from roboloc.io import TUM_POSITIONS_ONLY

    path = tmp_path / "truth.tum"
    write_estimates(path, _estimates(3), **FRAMES, positions_only=True)
    assert path.read_text(encoding="utf-8").splitlines()[1] == TUM_POSITIONS_ONLY
    assert read_trajectory(path).orientation is False
    write_estimates(path, _estimates(3), **FRAMES)  # replaced, unmarked
    assert read_trajectory(path).orientation is True
    for name in ("out.csv", "out.bag"):
        with pytest.raises(DataError, match="only a TUM file can be marked positions only"):
            write_estimates(tmp_path / name, _estimates(1), **FRAMES, positions_only=True)
    assert _leftovers(tmp_path) == ["truth.tum"]


@pytest.mark.parametrize("name", ["out.tum", "out.csv", "out.bag", "out.mcap"])
def test_missing_output_directory(tmp_path: Path, name: str) -> None:
    with pytest.raises(DataError, match=r"the directory .*nowhere does not exist"):
        write_estimates(tmp_path / "nowhere" / name, _estimates(1), **FRAMES)


def test_target_is_a_directory(tmp_path: Path) -> None:
    (tmp_path / "out.tum").mkdir()
    with pytest.raises(DataError, match=r"a directory of that name exists"):
        write_estimates(tmp_path / "out.tum", _estimates(1), **FRAMES)


def test_estimate_of_the_wrong_shape(tmp_path: Path) -> None:
    bad = [*_estimates(1), Gaussian(stamp=1.0, x=np.zeros(14), P=np.eye(15))]
    with pytest.raises(DataError, match=r"estimate 1 must have x of shape \(n,\) .* Got \(14,\)"):
        write_estimates(tmp_path / "out.csv", bad, **FRAMES)


def test_estimate_whose_covariance_does_not_match_its_bias_states(tmp_path: Path) -> None:
    bad = [Gaussian(stamp=1.0, x=np.zeros(17), P=np.eye(15))]
    with pytest.raises(DataError, match=r"estimate 0 must have .* Got \(17,\) and \(15, 15\)"):
        write_estimates(tmp_path / "out.tum", bad, **FRAMES)


@pytest.mark.parametrize("name", ["out.tum", "out.csv", "out.bag"])
def test_bias_states_are_not_written(tmp_path: Path, name: str) -> None:
    """Estimates of a filter with bias states (n = 17) write as the 15 variables do."""
    plain = _estimates(3)
    extended = []
    for g in plain:
        x = np.concatenate((g.x, [0.5, -0.01]))
        P = np.eye(17)
        P[:15, :15] = g.P
        extended.append(Gaussian(g.stamp, x, P))
    write_estimates(tmp_path / f"plain_{name}", plain, **FRAMES)
    write_estimates(tmp_path / f"extended_{name}", extended, **FRAMES)
    assert (tmp_path / f"plain_{name}").read_bytes() == (tmp_path / f"extended_{name}").read_bytes()


def test_stamp_that_is_not_finite(tmp_path: Path) -> None:
    bad = [Gaussian(stamp=math.nan, x=np.zeros(15), P=np.eye(15))]
    with pytest.raises(DataError, match=r"estimate 0 has the stamp nan"):
        write_estimates(tmp_path / "out.tum", bad, **FRAMES)


def test_negative_stamp_in_a_log(tmp_path: Path) -> None:
    bad = [Gaussian(stamp=-1.0, x=np.zeros(15), P=np.eye(15))]
    with pytest.raises(DataError, match=r"estimate 0 has the negative stamp -1\.0"):
        write_estimates(tmp_path / "out.bag", bad, **FRAMES)


def test_read_tum_bad_field_count(tmp_path: Path) -> None:
    path = tmp_path / "bad.tum"
    path.write_text("# header\n1 0 0 0 0 0 0 1\n\n2 0 0 0 0 0 1\n")
    with pytest.raises(DataError, match=r"bad\.tum, line 4: expected 8 numbers .* got 7 fields"):
        read_tum(path)


def test_read_tum_not_a_number(tmp_path: Path) -> None:
    path = tmp_path / "bad.tum"
    path.write_text("1 0 0 0 0 0 0 1\n2 0 zero 0 0 0 0 1\n")
    with pytest.raises(DataError, match=r"bad\.tum, line 2: could not convert"):
        read_tum(path)


def test_read_tum_missing_file(tmp_path: Path) -> None:
    with pytest.raises(DataError, match=r"Cannot read the trajectory .*none\.tum"):
        read_tum(tmp_path / "none.tum")


def test_write_records_unknown_extension(tmp_path: Path) -> None:
    with pytest.raises(DataError, match=r"unsupported extension '\.rosbag'; use \.bag"):
        write_records(tmp_path / "x.rosbag", [])


def test_write_records_two_types_on_one_topic(tmp_path: Path) -> None:
    pose = PoseMsg(
        stamp_ns=1,
        frame_id="map",
        pose=PoseWithCovariance(
            position=np.zeros(3), q_xyzw=np.array([0.0, 0, 0, 1]), covariance=np.eye(6)
        ),
    )
    transform = TransformMsg(
        stamp_ns=1,
        parent_frame="a",
        child_frame="b",
        translation=np.zeros(3),
        q_xyzw=np.array([0.0, 0, 0, 1]),
        static=False,
    )
    with pytest.raises(
        DataError, match=r"Message 1 on '/x' is a tf2_msgs/msg/TFMessage, but the topic"
    ):
        write_records(tmp_path / "x.bag", [("/x", 1, pose), ("/x", 2, [transform])])


@pytest.mark.parametrize("stamp", [-1, 1.5, True, 2**32 * 10**9])
def test_write_records_bad_stamp(tmp_path: Path, stamp: object) -> None:
    with pytest.raises(DataError, match=r"Message 0 on '/x': the stamp"):
        write_records(tmp_path / "x.bag", [("/x", stamp, [])])  # type: ignore[list-item]


def test_write_records_wrong_covariance_size(tmp_path: Path) -> None:
    pose = PoseMsg(
        stamp_ns=1,
        frame_id="map",
        pose=PoseWithCovariance(
            position=np.zeros(3), q_xyzw=np.array([0.0, 0, 0, 1]), covariance=np.eye(5)
        ),
    )
    with pytest.raises(DataError, match=r"Message 0 on '/p' cannot be written: cannot reshape"):
        write_records(tmp_path / "x.mcap", [("/p", 1, pose)])


def test_write_records_will_not_replace_a_directory(tmp_path: Path) -> None:
    write_records(tmp_path / "bagdir", [])
    with pytest.raises(DataError, match=r"a directory of that name exists"):
        write_records(tmp_path / "bagdir", [])


# ---------------------------------------------------------------------------------------------
# streaming: EstimateWriter


@pytest.mark.parametrize("name", ["out.tum", "out.csv", "out.bag", "out.mcap"])
def test_estimates_streamed_one_by_one_write_the_same_file(tmp_path: Path, name: str) -> None:
    estimates = _estimates(7)
    (tmp_path / "list").mkdir()
    (tmp_path / "stream").mkdir()
    write_estimates(tmp_path / "list" / name, estimates, **FRAMES)
    path = tmp_path / "stream" / name
    with EstimateWriter(path, **FRAMES) as out:
        for k, estimate in enumerate(estimates):
            out.add(estimate)
            assert out.count == k + 1
            # nothing at the target while the run goes on: it appears whole at the end
            assert not path.exists()
    assert path.read_bytes() == (tmp_path / "list" / name).read_bytes()
    assert _leftovers(tmp_path / "stream") == [name]


def test_write_estimates_takes_a_generator(tmp_path: Path) -> None:
    estimates = _estimates(5)
    write_estimates(tmp_path / "out.tum", (e for e in estimates), **FRAMES)
    times, _ = read_tum(tmp_path / "out.tum")
    np.testing.assert_array_equal(times, [e.stamp for e in estimates])


@pytest.mark.parametrize("name", ["out.tum", "out.csv", "out.bag", "out.mcap"])
def test_a_run_that_fails_midway_keeps_the_old_file(tmp_path: Path, name: str) -> None:
    path = tmp_path / name
    path.write_bytes(b"old")
    with (
        pytest.raises(RuntimeError, match="the run failed"),
        EstimateWriter(path, **FRAMES) as out,
    ):
        for estimate in _estimates(3):
            out.add(estimate)
        raise RuntimeError("the run failed")
    assert path.read_bytes() == b"old"
    assert _leftovers(tmp_path) == [name]


def test_a_bad_estimate_midway_leaves_nothing(tmp_path: Path) -> None:
    bad = Gaussian(stamp=math.inf, x=np.zeros(STATE_SIZE), P=np.eye(STATE_SIZE))
    with (
        pytest.raises(DataError, match=r"estimate 3 has the stamp inf"),
        EstimateWriter(tmp_path / "out.csv", **FRAMES) as out,
    ):
        for estimate in [*_estimates(3), bad]:
            out.add(estimate)
    assert _leftovers(tmp_path) == []


def test_a_csv_holds_one_state_layout(tmp_path: Path) -> None:
    from roboloc.core.layout import PLANAR

    planar = Gaussian(stamp=2e9, x=np.zeros(PLANAR.size), P=np.eye(PLANAR.size), layout=PLANAR)
    with pytest.raises(DataError, match=r"estimate 2 has the state .* one file holds one state"):
        write_estimates(tmp_path / "out.csv", [*_estimates(2), planar], **FRAMES)
    assert _leftovers(tmp_path) == []


def test_adding_to_a_writer_that_is_not_open(tmp_path: Path) -> None:
    out = EstimateWriter(tmp_path / "out.tum", **FRAMES)
    with pytest.raises(DataError, match=r"out\.tum: the writer is not open"):
        out.add(_estimates(1)[0])
    with out:
        out.add(_estimates(1)[0])
    with pytest.raises(DataError, match=r"out\.tum: the writer is not open"):
        out.add(_estimates(1)[0])
    assert read_tum(tmp_path / "out.tum")[0].shape == (1,)
