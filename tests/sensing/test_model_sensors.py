"""Range, landmark and wheel-speed sensors: messages, logs, config, pipeline, robust update."""

from __future__ import annotations

import logging
import math
from pathlib import Path

import numpy as np
import pytest

from roboloc.config import load_filter_config, parse_filter_params
from roboloc.config.maps import load_landmark_map, parse_landmark_map
from roboloc.core.ekf import Ekf, ekf_correct
from roboloc.core.models import (
    DiffDriveWheelSpeeds,
    ModelMeasurement,
    RangeBearingToLandmark,
    RangeToBeacon,
    huber_noise_scale,
)
from roboloc.core.state import STATE_SIZE, StateIndex
from roboloc.errors import ConfigError
from roboloc.io import open_log, write_records
from roboloc.localize.runner import Localizer, run_log
from roboloc.sensing.messages import LandmarkObservationMsg, RangeObservationMsg, WheelSpeedsMsg
from tests._records import NS_PER_S, T0_NS, odom_msg

BEACONS = {"a": (0.0, 0.0), "b": (6.0, 0.0), "c": (6.0, 5.0), "d": (0.0, 5.0)}


def _write_map(path: Path, text: str | None = None) -> Path:
    if text is None:
        text = "\n".join(f"{k}: [{x}, {y}]" for k, (x, y) in BEACONS.items()) + "\n"
    path.write_text(text, encoding="utf-8")
    return path


@pytest.fixture
def beacon_map(tmp_path: Path) -> Path:
    return _write_map(tmp_path / "beacons.yaml")


def _params(map_path: Path, **extra: object) -> dict[str, object]:
    params: dict[str, object] = {
        "frequency": 20,
        "two_d_mode": True,
        "world_frame": "map",
        "odom_frame": "odom",
        "map_frame": "map",
        "range0": "/uwb",
        "range0_map": str(map_path),
        "range0_planar": True,
        "landmark0": "/cam",
        "landmark0_map": str(map_path),
        "wheels0": "/wheels",
        "wheels0_track": 0.4,
        "initial_state": [1.0, 1.0] + [0.0] * 13,
        "initial_estimate_covariance": [0.5, 0.5, 1e-9, 1e-9, 1e-9, 0.3] + [0.1] * 9,
    }
    params.update(extra)
    return params


# -- messages and logs ----------------------------------------------------------------------------
RECORDS = [
    ("/uwb", T0_NS, RangeObservationMsg(T0_NS, "tag", "a", 2.5, 0.01)),
    ("/cam", T0_NS + 1, LandmarkObservationMsg(T0_NS + 1, "cam", "7", 1.0, -0.2, 0.01, 0.001)),
    ("/wheels", T0_NS + 2, WheelSpeedsMsg(T0_NS + 2, "base_link", 0.1, 0.2, 1e-3, 2e-3)),
]


@pytest.mark.parametrize("suffix", [".bag", ".mcap", ".db3"])
def test_observation_messages_round_trip_through_logs(tmp_path: Path, suffix: str) -> None:
    path = tmp_path / f"log{suffix}"
    write_records(path, RECORDS)
    with open_log(path) as log:
        assert log.topics["/uwb"].msgtype == "roboloc_msgs/msg/RangeObservation"
        assert log.topics["/cam"].msgtype == "roboloc_msgs/msg/LandmarkObservation"
        assert log.topics["/wheels"].msgtype == "roboloc_msgs/msg/WheelSpeeds"
        back = [(t, ns, r) for t, ns, r in log.messages(["/uwb", "/cam", "/wheels"])]
    assert back == RECORDS


def test_message_definitions_ship_as_msg_files() -> None:
    from roboloc.msg import MESSAGE_TYPES, definitions

    texts = definitions()
    assert set(texts) == set(MESSAGE_TYPES)
    assert "float64 bearing_variance" in texts["roboloc_msgs/msg/LandmarkObservation"]
    assert all(text.lstrip().startswith("#") for text in texts.values())


# -- map files ------------------------------------------------------------------------------------
def test_map_file_formats(tmp_path: Path) -> None:
    path = _write_map(
        tmp_path / "m.yaml",
        "a: [1, 2]\nb: [1, 2, 3]\n7: {position: [4, 5], std: 0.1}\n"
        "c: {position: [0, 1, 2], std: [0.1, 0.2]}\n",
    )
    landmarks = load_landmark_map(path)
    assert list(landmarks) == ["a", "b", "7", "c"]
    assert landmarks["a"].position == (1.0, 2.0, 0.0)
    assert landmarks["b"].position == (1.0, 2.0, 3.0)
    assert landmarks["7"].std == (0.1, 0.1, 0.1)
    assert landmarks["c"].std == (0.1, 0.2, 0.0)


@pytest.mark.parametrize(
    ("data", "match"),
    [
        ({}, "non-empty mapping"),
        ([1, 2], "non-empty mapping"),
        ({"a": [1]}, "list of 2 or 3 numbers"),
        ({"a": [1, "x"]}, "must hold numbers"),
        ({"a": [1, float("nan")]}, "finite"),
        ({"a": {"pos": [1, 2]}}, "unknown key 'pos'"),
        ({"a": {"std": 1}}, "no 'position'"),
        ({"a": {"position": [1, 2], "std": -1}}, "must not be negative"),
        ({7: [1, 2], "7": [3, 4]}, "given twice"),
        ({True: [1, 2]}, "strings or integers"),
    ],
)
def test_bad_map_entries_are_named(data: object, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        parse_landmark_map(data, source="m.yaml")


def test_missing_or_broken_map_file(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"range0_map.*no such file"):
        parse_filter_params(_params(tmp_path / "nope.yaml"))
    bad = _write_map(tmp_path / "bad.yaml", "a: [1, 2\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        parse_filter_params(_params(bad))


# -- configuration --------------------------------------------------------------------------------
def test_model_sensor_config(beacon_map: Path) -> None:
    cfg = parse_filter_params(
        _params(
            beacon_map,
            range0_rejection_threshold=5,
            range0_robust_threshold=2.5,
            range0_bias=0.1,
            range0_lever_arm=[0.1, 0.0, 0.3],
            wheels0_rejection_threshold=4,
        )
    )
    assert [s.name for s in cfg.sensors] == ["range0", "landmark0", "wheels0"]
    uwb = cfg.sensor("range0")
    assert uwb.pose_rejection_threshold == 5.0 and uwb.robust_threshold == 2.5
    assert uwb.bias == 0.1 and uwb.planar and uwb.lever_arm == (0.1, 0.0, 0.3)
    assert uwb.landmark_map is not None and len(uwb.landmark_map) == 4
    assert cfg.sensor("wheels0").track == 0.4
    assert cfg.sensor("wheels0").twist_rejection_threshold == 4.0
    assert math.isinf(cfg.sensor("landmark0").robust_threshold)


def test_map_is_found_relative_to_the_config_file(tmp_path: Path) -> None:
    (tmp_path / "maps").mkdir()
    _write_map(tmp_path / "maps" / "beacons.yaml")
    config_file = tmp_path / "config.yaml"
    config_file.write_text(
        "ekf:\n  ros__parameters:\n    range0: /uwb\n    range0_map: maps/beacons.yaml\n",
        encoding="utf-8",
    )
    cfg = load_filter_config(config_file)
    landmarks = cfg.sensor("range0").landmark_map
    assert landmarks is not None and landmarks["c"].position == (6.0, 5.0, 0.0)


@pytest.mark.parametrize(
    ("extra", "match"),
    [
        ({"range0_mapfile": "x"}, "Did you mean 'range0_map'"),
        ({"landmark0_estimate_scale": True}, "landmark sensors take"),  # an offset, no scale
        ({"wheels0_track": 0.0}, "greater than 0"),
        ({"wheels0_track": "wide"}, "must be a number"),
        ({"range0_lever_arm": [0.1, 0.2]}, "list of 3 numbers"),
        ({"range0_robust_threshold": 0}, "greater than 0"),
        ({"range0_rejection_threshold": -1}, "greater than 0"),
        ({"range0_planar": 1}, "boolean"),
        ({"range0_bias": float("nan")}, "finite"),
        ({"range1": "/uwb2"}, "needs a 'range1_map'"),
        ({"range0_config": [True] * 15}, "range sensors take"),
    ],
)
def test_bad_model_sensor_settings(beacon_map: Path, extra: dict[str, object], match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        parse_filter_params(_params(beacon_map, **extra))


def test_wheels_need_a_track(beacon_map: Path) -> None:
    params = _params(beacon_map)
    del params["wheels0_track"]
    with pytest.raises(ConfigError, match="needs a 'wheels0_track'"):
        parse_filter_params(params)


# -- the pipeline ---------------------------------------------------------------------------------
def _localizer(beacon_map: Path, **extra: object) -> Localizer:
    return Localizer(parse_filter_params(_params(beacon_map, **extra)))


def test_observations_become_model_measurements(beacon_map: Path) -> None:
    loc = _localizer(beacon_map, range0_rejection_threshold=4, range0_robust_threshold=2)
    [rng] = loc.pipeline.convert_model("/uwb", RangeObservationMsg(T0_NS, "", "b", 3.0, 0.04))
    assert isinstance(rng.model, RangeToBeacon) and rng.model.planar
    np.testing.assert_array_equal(rng.model.beacon, [6.0, 0.0, 0.0])
    assert rng.z.tolist() == [3.0] and rng.R.tolist() == [[0.04]]
    assert rng.threshold == 4.0 and rng.robust_threshold == 2.0
    assert rng.stamp == pytest.approx(T0_NS * 1e-9) and rng.source == "range0"
    msg = LandmarkObservationMsg(T0_NS, "", "c", 2.0, 3.5, 0.01, 0.0)
    [lm] = loc.pipeline.convert_model("/cam", msg)
    assert isinstance(lm.model, RangeBearingToLandmark)
    assert lm.z[1] == pytest.approx(3.5 - 2 * math.pi)  # wrapped
    assert lm.R[1, 1] == pytest.approx(1e-9)  # a zero variance is raised to the floor
    [wh] = loc.pipeline.convert_model("/wheels", WheelSpeedsMsg(T0_NS, "", 0.5, 0.7, 1e-3, 1e-3))
    assert isinstance(wh.model, DiffDriveWheelSpeeds) and wh.model.track_m == 0.4


def test_map_uncertainty_is_added_to_the_noise(tmp_path: Path) -> None:
    path = _write_map(tmp_path / "m.yaml", "a: {position: [3, 4], std: 0.2}\n")
    loc = Localizer(parse_filter_params({"range0": "/uwb", "range0_map": str(path)}))
    [m] = loc.pipeline.convert_model("/uwb", RangeObservationMsg(T0_NS, "", "a", 5.0, 0.01))
    # robot at the origin: the whole direction (0.6, 0.8) sees std 0.2 on both axes
    assert m.R[0, 0] == pytest.approx(0.01 + 0.04)


BAD = [
    ("/uwb", RangeObservationMsg(T0_NS, "", "zz", 1.0, 0.01), "unknown landmark id"),
    ("/uwb", RangeObservationMsg(T0_NS, "", "a", math.nan, 0.01), "non-finite value"),
    ("/uwb", RangeObservationMsg(T0_NS, "", "a", 1.0, math.inf), "non-finite covariance"),
    ("/uwb", RangeObservationMsg(T0_NS, "", "a", 1.0, -0.01), "negative variance"),
    ("/uwb", RangeObservationMsg(T0_NS, "", "a", -1.0, 0.01), "negative range"),
    ("/uwb", RangeObservationMsg(0, "", "a", 1.0, 0.01), "zero timestamp"),
    ("/cam", LandmarkObservationMsg(T0_NS, "", "q", 1.0, 0.0, 0.01, 0.01), "unknown landmark id"),
    ("/cam", LandmarkObservationMsg(T0_NS, "", "a", 1.0, math.inf, 0.01, 0.01), "non-finite value"),
    ("/cam", LandmarkObservationMsg(T0_NS, "", "a", 1.0, 0.0, 0.01, -1.0), "negative variance"),
    ("/wheels", WheelSpeedsMsg(T0_NS, "", math.nan, 0.0, 0.01, 0.01), "non-finite value"),
    ("/wheels", WheelSpeedsMsg(T0_NS, "", 0.0, 0.0, math.nan, 0.01), "non-finite covariance"),
    ("/wheels", RangeObservationMsg(T0_NS, "", "a", 1.0, 0.01), "wrong message type"),
    ("/uwb", WheelSpeedsMsg(T0_NS, "", 0.0, 0.0, 0.01, 0.01), "wrong message type"),
]


@pytest.mark.parametrize(("topic", "msg", "reason"), BAD, ids=[b[2] for b in BAD])
def test_bad_observations_are_dropped_and_counted(
    beacon_map: Path, topic: str, msg: object, reason: str, caplog: pytest.LogCaptureFixture
) -> None:
    loc = _localizer(beacon_map)
    with caplog.at_level(logging.WARNING, logger="roboloc"):
        assert loc.handle(topic, msg) == 0
    assert loc.diagnostics.stats(topic).dropped == {reason: 1}
    assert topic in caplog.text and "dropped" in caplog.text


def test_odometry_on_a_wheels_topic_is_the_wrong_type(beacon_map: Path) -> None:
    loc = _localizer(beacon_map)
    assert loc.handle("/wheels", odom_msg(T0_NS)) == 0
    assert loc.diagnostics.stats("/wheels").dropped == {"wrong message type": 1}


def test_stamps_are_checked_per_id(beacon_map: Path) -> None:
    loc = _localizer(beacon_map)
    assert loc.handle("/uwb", RangeObservationMsg(T0_NS, "", "a", 1.0, 0.01)) == 1
    assert loc.handle("/uwb", RangeObservationMsg(T0_NS, "", "b", 5.0, 0.01)) == 1
    assert loc.handle("/uwb", RangeObservationMsg(T0_NS, "", "a", 1.0, 0.01)) == 0
    assert loc.handle("/uwb", RangeObservationMsg(T0_NS - 1, "", "b", 1.0, 0.01)) == 0
    assert loc.diagnostics.stats("/uwb").dropped == {
        "repeated timestamp": 1,
        "timestamp went back": 1,
    }


# -- the robust update ----------------------------------------------------------------------------
def test_huber_scale() -> None:
    assert huber_noise_scale(4.0, 3.0) == 1.0
    assert huber_noise_scale(36.0, 3.0) == pytest.approx(2.0)
    assert huber_noise_scale(1e6, math.inf) == 1.0
    assert huber_noise_scale(math.nan, 3.0) == 1.0


def test_robust_update_bounds_the_pull_of_an_outlier() -> None:
    x, P = np.zeros(STATE_SIZE), np.eye(STATE_SIZE) * 0.01
    model = RangeToBeacon(np.array([5.0, 0.0, 0.0]), planar=True)
    R = np.eye(1) * 0.01
    shifts = []
    for error in (0.1, 2.0, 8.0):
        z = np.array([5.0 + error])
        plain = ekf_correct(x, P, ModelMeasurement("u", "/u", 0.0, model, z, R))
        robust = ekf_correct(
            x, P, ModelMeasurement("u", "/u", 0.0, model, z, R, robust_threshold=2.0)
        )
        assert plain[2].status == robust[2].status == "fused"
        assert abs(robust[0][0]) <= abs(plain[0][0]) + 1e-15
        np.testing.assert_allclose(robust[1], robust[1].T)
        assert np.linalg.eigvalsh(robust[1]).min() > 0.0
        shifts.append((abs(plain[0][0]), abs(robust[0][0])))
    # the plain update moves in proportion to the error; the robust one by a bounded amount
    assert shifts[2][0] == pytest.approx(80 * shifts[0][0])
    assert shifts[2][1] < 1.2 * shifts[1][1]
    # a small error (within the threshold) is fused exactly as without the option
    assert shifts[0][0] == pytest.approx(shifts[0][1])


@pytest.mark.parametrize("seed", [3, 4])
def test_robust_update_keeps_localizing_through_outliers(seed: int) -> None:
    beacons = [np.array([bx, by, 0.0]) for bx, by in BEACONS.values()]
    truth = np.array([2.0, 3.0])
    errors = {}
    P0 = np.eye(STATE_SIZE) * 1e-6
    P0[0, 0] = P0[1, 1] = 0.25
    for k in (math.inf, 2.0):
        rng = np.random.default_rng(seed)
        ekf = Ekf(process_noise=np.eye(STATE_SIZE) * 1e-6, initial_covariance=P0)
        ekf.x[0:2] = [2.3, 2.8]
        t = 0.0
        for step in range(200):
            b = beacons[step % 4]
            t += 0.05
            r = float(np.linalg.norm(truth - b[:2])) + rng.normal(0.0, 0.05)
            if step % 5 == 3:
                r += rng.uniform(2.0, 4.0)  # a multipath outlier, always long
            m = ModelMeasurement(
                "u", "/u", t, RangeToBeacon(b, planar=True), np.array([r]), np.eye(1) * 0.0025,
                robust_threshold=k,
            )  # fmt: skip
            ekf.process(m)
        errors[k] = float(np.linalg.norm(ekf.x[:2] - truth))
    assert errors[2.0] < 0.1 < 0.3 < errors[math.inf]


# -- end to end through a log ---------------------------------------------------------------------
def _drive_circle(n: int) -> tuple[list[tuple[str, int, object]], np.ndarray]:
    """A robot on a circle (v = 0.5 m/s, w = 0.25 rad/s) seen by wheels, UWB and a camera."""
    rng = np.random.default_rng(11)
    v, w, track, dt = 0.5, 0.25, 0.4, 0.05
    x, y, yaw = 1.0, 1.0, 0.0
    items: list[tuple[str, int, object]] = []
    truth = []
    beacons = list(BEACONS.items())
    for k in range(n):
        stamp = T0_NS + k * int(dt * NS_PER_S)
        left = v - w * track / 2 + rng.normal(0.0, 0.01)
        right = v + w * track / 2 + rng.normal(0.0, 0.01)
        items.append(
            ("/wheels", stamp, WheelSpeedsMsg(stamp, "base_link", left, right, 1e-4, 1e-4))
        )
        bid, (bx, by) = beacons[k % 4]
        r = math.hypot(x - bx, y - by) + rng.normal(0.0, 0.03)
        items.append(("/uwb", stamp + 1, RangeObservationMsg(stamp + 1, "tag", bid, r, 9e-4)))
        if k % 3 == 0:
            lid, (lx, ly) = beacons[(k // 3) % 4]
            rb = math.hypot(lx - x, ly - y) + rng.normal(0.0, 0.03)
            bearing = math.atan2(ly - y, lx - x) - yaw + rng.normal(0.0, 0.01)
            msg = LandmarkObservationMsg(stamp + 2, "cam", lid, rb, bearing, 9e-4, 1e-4)
            items.append(("/cam", stamp + 2, msg))
        truth.append((stamp * 1e-9, x, y))
        x += v * math.cos(yaw) * dt
        y += v * math.sin(yaw) * dt
        yaw += w * dt
    return items, np.array(truth)


def test_wheels_ranges_and_bearings_track_a_robot_end_to_end(
    tmp_path: Path, beacon_map: Path
) -> None:
    items, truth = _drive_circle(400)
    items.append(("/uwb", T0_NS + 5, RangeObservationMsg(T0_NS + 5, "tag", "nope", 1.0, 0.01)))
    items.sort(key=lambda item: item[1])
    log = tmp_path / "log.mcap"
    write_records(log, items)
    result = run_log(parse_filter_params(_params(beacon_map)), log)
    assert result.topics["/uwb"].dropped == {"unknown landmark id": 1}
    assert result.topics["/wheels"].fused == 400
    est = {round(g.stamp, 3): g.x for g in result.estimates}
    errors = [
        math.hypot(est[key][0] - tx, est[key][1] - ty)
        for t, tx, ty in truth
        if (key := round(t, 3)) in est
    ]
    assert len(errors) > 300
    assert float(np.sqrt(np.mean(np.square(errors[50:])))) < 0.05
    assert result.final is not None
    assert result.final.x[StateIndex.VX] == pytest.approx(0.5, abs=0.05)
