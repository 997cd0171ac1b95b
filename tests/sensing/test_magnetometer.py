"""Magnetometers (magN): levelled heading, disturbance check, bad input, config, filter."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import numpy.typing as npt
import pytest

from roboloc.config import MagnetometerSettings, parse_filter_params
from roboloc.config.sensor_kinds import SENSOR_TABLE
from roboloc.core.layout import OMNI_3D
from roboloc.core.models import ModelMeasurement
from roboloc.diagnostics import Diagnostics
from roboloc.errors import ConfigError
from roboloc.frames import matrix_from_rpy
from roboloc.localize.runner import Localizer
from roboloc.sensing._magnetometer import read_field
from roboloc.sensing._model_sensors import ModelSensors
from roboloc.sensing.messages import MagneticFieldMsg
from tests._records import NS_PER_S, T0_NS

FloatArray = npt.NDArray[np.float64]
#: a field like Berlin's: 18 uT horizontal, dip 68 degrees (tesla)
HORIZONTAL_T = 18e-6
DIP = math.radians(68.0)
COV = np.eye(3) * (0.2e-6) ** 2


def _world_field(declination: float = 0.0, *, scale: float = 1.0, dip: float = DIP) -> FloatArray:
    """The field in ENU: towards magnetic north, pointing down by ``dip``; ``scale`` times the
    norm of :data:`HORIZONTAL_T` at :data:`DIP`."""
    norm = scale * HORIZONTAL_T / math.cos(DIP)
    h = norm * math.cos(dip)
    return np.array([h * math.sin(declination), h * math.cos(declination), -norm * math.sin(dip)])


def _body_field(roll: float, pitch: float, yaw: float, world: FloatArray) -> FloatArray:
    return np.asarray(matrix_from_rpy(roll, pitch, yaw).T @ world)


def _msg(stamp_ns: int, field: FloatArray, cov: FloatArray = COV) -> MagneticFieldMsg:
    return MagneticFieldMsg(stamp_ns, "base_link", np.asarray(field, float), np.asarray(cov))


@pytest.mark.parametrize(
    ("roll_deg", "pitch_deg", "yaw_deg"),
    [
        (0.0, 0.0, 0.0),
        (0.0, 0.0, 135.0),
        (30.0, 0.0, -60.0),
        (0.0, -40.0, 170.0),
        (-25.0, 50.0, 10.0),
        (170.0, 20.0, -100.0),
        (10.0, 80.0, 45.0),
    ],
)
@pytest.mark.parametrize("declination_deg", [0.0, 4.5, -12.0])
def test_heading_from_a_field_at_any_attitude(
    roll_deg: float, pitch_deg: float, yaw_deg: float, declination_deg: float
) -> None:
    roll, pitch, yaw = (math.radians(a) for a in (roll_deg, pitch_deg, yaw_deg))
    declination = math.radians(declination_deg)
    settings = MagnetometerSettings(declination_rad=declination)
    field = _body_field(roll, pitch, yaw, _world_field(declination))
    reading = read_field(_msg(T0_NS, field), roll=roll, pitch=pitch, settings=settings)
    assert math.remainder(reading.yaw - yaw, 2 * math.pi) == pytest.approx(0.0, abs=1e-9)
    assert reading.dip == pytest.approx(DIP, abs=1e-9)
    assert reading.norm == pytest.approx(HORIZONTAL_T / math.cos(DIP), rel=1e-9)
    # the field's own noise over the horizontal field, plus the configured heading noise
    expected = (0.2e-6 / HORIZONTAL_T) ** 2 + math.radians(2.0) ** 2
    assert reading.yaw_variance == pytest.approx(expected, rel=1e-9)


def test_a_wrong_tilt_gives_a_wrong_heading_and_dip() -> None:
    """The levelling uses the filter's roll and pitch, so a tilt error shows in the dip."""
    field = _body_field(math.radians(20.0), 0.0, 0.3, _world_field())
    reading = read_field(_msg(T0_NS, field), roll=0.0, pitch=0.0, settings=MagnetometerSettings())
    assert abs(reading.dip - DIP) > math.radians(5.0)


class _Sensors:
    """ModelSensors for one mag sensor, the state level at yaw 0."""

    def __init__(self, **settings: object) -> None:
        params: dict[str, object] = {
            "mag0": "/mag",
            **{f"mag0_{k}": v for k, v in settings.items()},
        }
        (self.sensor,) = parse_filter_params(params, source="test").sensors
        self.state = np.zeros(OMNI_3D.size)
        self.diagnostics = Diagnostics()
        state: Callable[[], FloatArray] = lambda: self.state  # noqa: E731
        self.models = ModelSensors(self.diagnostics, state, 1e-9, layout=OMNI_3D)

    def feed(self, t_s: float, field: FloatArray, cov: FloatArray = COV) -> bool:
        out: list[ModelMeasurement] = []
        msg = _msg(T0_NS + round(t_s * NS_PER_S), field, cov)
        self.models.convert(self.sensor, "/mag", msg, out)
        return bool(out)

    @property
    def dropped(self) -> dict[str, int]:
        return dict(self.diagnostics.stats("/mag").dropped)


def test_a_disturbed_field_is_rejected_and_counted() -> None:
    s = _Sensors()
    clean = _body_field(0.0, 0.0, 0.4, _world_field())
    assert all(s.feed(0.01 * k, clean) for k in range(50))
    disturbed = _body_field(0.0, 0.0, 0.4, _world_field(scale=1.3, dip=DIP + math.radians(10.0)))
    assert not s.feed(0.6, disturbed)
    assert s.dropped == {"magnetic disturbance": 1}
    # norm alone (+30 %) and dip alone (+10 degrees) are each enough
    assert not s.feed(0.61, clean * 1.3)
    assert not s.feed(0.62, _body_field(0.0, 0.0, 0.4, _world_field(dip=DIP + math.radians(10.0))))
    assert s.dropped == {"magnetic disturbance": 3}
    # within the tolerances (5 % and 2 degrees) the field is fused, and the clean one again
    assert s.feed(0.63, clean * 1.05)
    assert s.feed(0.64, _body_field(0.0, 0.0, 0.4, _world_field(dip=DIP + math.radians(2.0))))
    assert s.feed(0.65, clean)
    reference = s.models.magnetometer_reference("mag0")
    assert reference is not None and reference.norm == pytest.approx(
        HORIZONTAL_T / math.cos(DIP), rel=0.01
    )


def test_a_lasting_disturbance_becomes_the_new_reference() -> None:
    s = _Sensors(disturbance_timeout=5.0)
    clean = _body_field(0.0, 0.0, 0.0, _world_field())
    assert s.feed(0.0, clean) and s.feed(0.1, clean)
    moved = clean * 1.5
    rejected = [not s.feed(1.0 + 0.5 * k, moved) for k in range(12)]
    # 1.0 .. 5.5 s: disturbed; at 6.0 s it has lasted 5 s and becomes the reference
    assert rejected == [True] * 10 + [False, False]
    assert s.dropped == {"magnetic disturbance": 10}
    reference = s.models.magnetometer_reference("mag0")
    assert reference is not None and reference.resets == 1


@pytest.mark.parametrize(
    ("field", "cov", "reason"),
    [
        ([math.nan, 1e-5, -4e-5], COV, "non-finite value"),
        ([0.0, math.inf, -4e-5], COV, "non-finite value"),
        ([0.0, 0.0, 0.0], COV, "zero field"),
        ([0.0, 2e-5, -4e-5], np.full((3, 3), math.nan), "non-finite covariance"),
        ([0.0, 2e-5, -4e-5], np.diag([1e-12, -1e-12, 1e-12]), "negative variance"),
        ([1e-8, 0.0, -4e-5], COV, "field nearly vertical"),
    ],
)
def test_bad_fields_are_dropped_with_a_reason(
    field: list[float], cov: FloatArray, reason: str
) -> None:
    s = _Sensors()
    assert not s.feed(0.0, np.array(field), cov)
    assert s.dropped == {reason: 1}
    # a good field afterwards is used: the bad one did not start the reference
    assert s.feed(0.1, _body_field(0.0, 0.0, 0.0, _world_field()))


def test_stamps_must_increase() -> None:
    s = _Sensors()
    clean = _body_field(0.0, 0.0, 0.0, _world_field())
    assert s.feed(1.0, clean)
    assert not s.feed(1.0, clean) and not s.feed(0.5, clean)
    assert s.dropped == {"repeated timestamp": 1, "timestamp went back": 1}


def test_config_keys_and_defaults() -> None:
    assert "magnetic_declination_radians" in SENSOR_TABLE["mag"].suffixes
    (default,) = parse_filter_params({"mag0": "/mag"}, source="test").sensors
    assert default.magnetometer == MagnetometerSettings()
    assert default.pose_rejection_threshold == math.inf
    params = {
        "mag0": "/mag",
        "mag0_magnetic_declination_radians": 0.07,
        "mag0_heading_variance": 0.01,
        "mag0_norm_tolerance": 0.2,
        "mag0_dip_tolerance": 0.1,
        "mag0_reference_time_constant": 3,
        "mag0_disturbance_timeout": 20.0,
        "mag0_rejection_threshold": 5.0,
    }
    (sensor,) = parse_filter_params(params, source="test").sensors
    assert sensor.magnetometer == MagnetometerSettings(
        declination_rad=0.07,
        heading_variance=0.01,
        norm_tolerance=0.2,
        dip_tolerance_rad=0.1,
        reference_time_constant_s=3.0,
        disturbance_timeout_s=20.0,
    )
    assert sensor.pose_rejection_threshold == 5.0


@pytest.mark.parametrize(
    ("key", "value", "match"),
    [
        ("magnetic_declination_radians", 4.0, "'mag0_magnetic_declination_radians' parameter"),
        ("heading_variance", -1.0, "'mag0_heading_variance' parameter"),
        ("norm_tolerance", 0.0, "'mag0_norm_tolerance' parameter"),
        ("dip_tolerance", "wide", "'mag0_dip_tolerance' parameter"),
        ("reference_time_constant", 0, "'mag0_reference_time_constant' parameter"),
        ("disturbance_timeout", -5.0, "'mag0_disturbance_timeout' parameter"),
        ("declination", 0.1, "mag sensors take: "),
    ],
)
def test_bad_config_values_are_named(key: str, value: object, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        parse_filter_params({"mag0": "/mag", f"mag0_{key}": value}, source="test")


@pytest.mark.parametrize("filter_type", ["ekf", "ukf"])
def test_the_filter_turns_to_the_magnetometer_heading(filter_type: str) -> None:
    """A standing robot that starts at yaw 0 turns to the heading its magnetometer reads."""
    truth_yaw = math.radians(-120.0)
    params: dict[str, object] = {
        "filter_type": filter_type,
        "frequency": 50,
        "mag0": "/mag",
        "mag0_magnetic_declination_radians": 0.05,
        "initial_estimate_covariance": [1e-6] * 5 + [1.0] + [1e-6] * 9,
    }
    localizer = Localizer(parse_filter_params(params, source="test"))
    field = _body_field(0.0, 0.0, truth_yaw, _world_field(0.05))
    for k in range(1, 101):
        stamp = T0_NS + k * NS_PER_S // 50
        localizer.handle("/mag", _msg(stamp, field))
        localizer.tick(stamp * 1e-9)
    stats = localizer.topic_stats["/mag"]
    assert stats.fused == 100 and stats.dropped_total == 0
    final = localizer.finish()
    assert final is not None
    yaw = float(final.x[OMNI_3D.index("yaw")])
    assert math.remainder(yaw - truth_yaw, 2 * math.pi) == pytest.approx(0.0, abs=0.01)
