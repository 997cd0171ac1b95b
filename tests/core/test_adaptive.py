"""The adaptive noise scales, the chi-square quantiles and the divergence recovery of the
fusion loop (issue 18, items 1-3)."""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np
import numpy.typing as npt
import pytest
from scipy.stats import chi2, norm

from roboloc.core.adaptive import (
    AdaptiveNoise,
    DivergenceMonitor,
    DivergenceSettings,
    NoiseScale,
    chi2_survival,
    chi2_upper_quantile,
    inflate,
    normal_upper_quantile,
)
from roboloc.core.ekf import Ekf
from roboloc.core.fusion import FusionLoop, FusionSettings
from roboloc.core.measurement import Measurement
from roboloc.core.state import STATE_SIZE
from roboloc.core.ukf import Ukf
from roboloc.errors import ConfigError

VX, VY, VYAW = 6, 7, 11
FloatArray = npt.NDArray[np.float64]


@pytest.mark.parametrize("p", [0.4, 0.05, 1e-3, 1e-4, 1e-9])
def test_the_normal_quantile_matches_scipy(p: float) -> None:
    assert normal_upper_quantile(p) == pytest.approx(float(norm.isf(p)), rel=1e-10)


@pytest.mark.parametrize("dof", [1, 2, 3, 6, 20, 60, 300])
@pytest.mark.parametrize("p", [0.3, 1e-4, 1e-9])
def test_the_chi2_quantile_matches_scipy(dof: int, p: float) -> None:
    assert chi2_upper_quantile(dof, p) == pytest.approx(float(chi2.isf(p, dof)), rel=1e-8)
    assert chi2_survival(float(chi2.isf(p, dof)), dof) == pytest.approx(p, rel=1e-8)


def test_quantile_arguments_are_checked() -> None:
    with pytest.raises(ValueError, match="'probability' must be in"):
        normal_upper_quantile(0.0)
    with pytest.raises(ValueError, match="'dof' must be at least 1"):
        chi2_upper_quantile(0, 1e-4)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"window": 1}, "'window' parameter must be at least 2"),
        ({"lower": 0.0}, "'bounds' parameter must be two finite numbers"),
        ({"lower": 2.0, "upper": 1.0}, "'bounds' parameter must be two finite numbers"),
        ({"outlier": 1.0}, "'outlier' parameter must be a finite number above 1"),
        (
            {"estimator": "mean"},
            "'estimator' parameter must be one of nis, whiteness, position, rows. Got 'mean'",
        ),
    ],
)
def test_adaptive_noise_settings_are_checked(kwargs: dict[str, float], match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        AdaptiveNoise(**kwargs)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"window": 0}, "'window' parameter must be at least 1"),
        ({"probability": 0.5}, "'probability' parameter must be in"),
        ({"max_inflation": 0.5}, "'max_inflation' parameter must be a finite number >= 1"),
    ],
)
def test_divergence_settings_are_checked(kwargs: dict[str, float], match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        DivergenceSettings(**kwargs)  # type: ignore[arg-type]


def test_a_scale_stays_in_its_bounds_and_bounds_an_outliers_influence() -> None:
    scale = NoiseScale(AdaptiveNoise(window=2, lower=0.5, upper=4.0, outlier=10.0))
    for _ in range(20):
        scale.update(0.0, 2)
    assert scale.value == 0.5
    for _ in range(20):
        scale.update(18.0, 2)  # 9 per dof: inside the outlier limit
    assert scale.value == 4.0
    scale = NoiseScale(AdaptiveNoise(window=10, outlier=10.0))
    scale.update(1e9, 2)  # counted as 10 per dof: at most (10 - 1) / 10 more
    assert scale.value == pytest.approx(1.9)
    scale.update(math.nan, 2)
    assert scale.value == pytest.approx(1.9) and scale.samples == 1


def test_inflate_scales_the_block_and_keeps_the_covariance_positive() -> None:
    rng = np.random.default_rng(3)
    A = rng.normal(size=(5, 5))
    P = A @ A.T + np.eye(5)
    before = P.copy()
    inflate(P, [1, 3], 16.0)
    assert P[1, 1] == pytest.approx(16.0 * before[1, 1])
    assert P[1, 3] == pytest.approx(16.0 * before[1, 3])
    assert P[1, 0] == pytest.approx(4.0 * before[1, 0])
    assert P[0, 2] == before[0, 2]
    assert np.all(np.linalg.eigvalsh(P) > 0.0)


def test_the_monitor_trips_on_a_persistent_offset_not_on_one_outlier() -> None:
    monitor = DivergenceMonitor(DivergenceSettings(window=10, probability=1e-4))
    rng = np.random.default_rng(5)
    consistent = [monitor.record("s", float(v), 2) for v in rng.chisquare(2, 200)]
    assert max(consistent) == 0.0
    assert monitor.record("s", 1e4, 2) == 0.0  # one outlier alone: capped at its quantile
    factors = [monitor.record("s", 400.0, 2) for _ in range(5)]
    assert factors[0] == 0.0 and max(factors) > 100.0  # a few in a row trip it


# -- the constructed case of the issue: a sensor whose true noise is 3x its reported one -------
def _filter(kind: str) -> Ekf | Ukf:
    q = np.eye(STATE_SIZE) * 1e-3
    if kind == "ukf":
        return Ukf(process_noise=q, initial_covariance=np.eye(STATE_SIZE))
    return Ekf(process_noise=q, initial_covariance=np.eye(STATE_SIZE))


def _straight_drive(
    loop: FusionLoop, rng: np.random.Generator, *, true: FloatArray, reported: FloatArray
) -> Iterator[int]:
    """60 s at 50 Hz of a robot driving straight at 1 m/s: an odometry twist (vx, vy, vyaw)
    with noise of std ``true`` reporting ``reported``, trusted position fixes (0.1 m, as
    reported) at 5 Hz; yields after each step's update."""
    for k in range(3000):
        t = 0.02 * k
        twist = np.array([1.0, 0.0, 0.0]) + rng.normal(0.0, true)
        loop.add(
            Measurement.create("odom0_twist", "/odom", t, [VX, VY, VYAW], twist,
                               np.diag(reported**2))
        )  # fmt: skip
        if k % 10 == 0:
            xy = np.array([t, 0.0]) + rng.normal(0.0, 0.1, 2)
            loop.add(Measurement.create("pose0_pose", "/gps", t, [0, 1], xy, np.eye(2) * 0.01))
        loop.update(t)
        yield k


@pytest.mark.parametrize("kind", ["ekf", "ukf"])
def test_a_3x_noisier_sensor_gets_a_scale_of_9_within_20_percent(kind: str) -> None:
    """A robot driving straight at 1 m/s: trusted position fixes (0.1 m, as reported) and an
    odometry twist (vx, vy, vyaw) reporting a standard deviation 3x below its real noise."""
    rng = np.random.default_rng(18)
    settings = FusionSettings(adaptive_noise=(("odom0", AdaptiveNoise()),))
    loop = FusionLoop(_filter(kind), settings)
    reported = np.array([0.02, 0.02, 0.01])
    history = []
    for _ in _straight_drive(loop, rng, true=3.0 * reported, reported=reported):
        assert loop.adaptation is not None
        history.append(loop.adaptation.scales["odom0_twist"].value)
    assert loop.adaptation is not None
    assert "pose0_pose" not in loop.adaptation.scales  # its noise is not adapted
    assert history[-1] == pytest.approx(9.0, rel=0.2)
    assert float(np.mean(history[1500:])) == pytest.approx(9.0, rel=0.1)
    assert history[200] > 6.0  # within 4 s of data most of the way there


@pytest.mark.parametrize("kind", ["ekf", "ukf"])
def test_the_rows_estimator_scales_only_the_row_that_is_wrong(kind: str) -> None:
    """The same drive, the odometry's vx 3x noisier than it reports, its vy and vyaw as
    reported: one scale per row ("rows") finds 9 on vx and keeps vy and vyaw near 1, where one
    scale for the source would inflate them all."""
    rng = np.random.default_rng(21)
    rows = AdaptiveNoise(estimator="rows")
    loop = FusionLoop(_filter(kind), FusionSettings(adaptive_noise=(("odom0", rows),)))
    reported = np.array([0.02, 0.02, 0.01])
    true = reported * np.array([3.0, 1.0, 1.0])
    history = []
    for _ in _straight_drive(loop, rng, true=true, reported=reported):
        assert loop.adaptation is not None
        scale = loop.adaptation.scales.get("odom0_twist")
        if scale is not None and scale.rows is not None:  # from the first learnt twist on
            history.append(scale.rows.copy())
    assert len(history) > 2900
    values = np.array(history)
    late = values[1500:].mean(axis=0)
    assert late[0] == pytest.approx(9.0, rel=0.2)
    assert late[1] == pytest.approx(1.0, rel=0.2)
    assert late[2] == pytest.approx(1.0, rel=0.2)
    assert loop.adaptation is not None
    reported_value = loop.adaptation.scales["odom0_twist"].value  # their geometric mean
    assert reported_value == pytest.approx(float(np.exp(np.mean(np.log(values[-1])))))


def test_row_scales_start_afresh_when_the_size_changes_and_skip_nan() -> None:
    scale = NoiseScale(AdaptiveNoise(window=2, estimator="rows"))
    scale.update_rows(np.array([3.0, math.nan]))
    assert scale.rows is not None
    assert scale.rows.tolist() == [2.0, 1.0]  # 1 * (1 + (3 - 1) / 2); the NaN row unchanged
    scale.update_rows(np.array([1.0, 1.0, 1.0]))
    assert scale.rows.tolist() == [1.0, 1.0, 1.0]
    scale.reset()
    assert scale.rows is None and scale.value == 1.0


def test_a_consistent_sensor_keeps_a_scale_near_1() -> None:
    rng = np.random.default_rng(4)
    settings = FusionSettings(adaptive_noise=(("pose0", AdaptiveNoise()),))
    loop = FusionLoop(_filter("ekf"), settings)
    values = []
    for k in range(2000):
        t = 0.1 * k
        xy = rng.normal(0.0, 0.3, 2)
        loop.add(Measurement.create("pose0_pose", "/gps", t, [0, 1], xy, np.eye(2) * 0.09))
        loop.update(t)
        assert loop.adaptation is not None
        values.append(loop.adaptation.scales["pose0_pose"].value)
    assert float(np.mean(values[500:])) == pytest.approx(1.0, rel=0.1)


def test_the_process_scale_grows_when_the_motion_noise_is_too_small() -> None:
    """A random walk of the position 10x (std) the configured process noise: trusted fixes
    tell the process-noise scale, which rises far above 1."""
    rng = np.random.default_rng(6)
    q = np.eye(STATE_SIZE) * 1e-4
    ekf = Ekf(process_noise=q, initial_covariance=np.eye(STATE_SIZE))
    settings = FusionSettings(adaptive_process_noise=AdaptiveNoise(window=50, upper=1000.0))
    loop = FusionLoop(ekf, settings)
    position = np.zeros(2)
    for k in range(3000):
        t = 0.1 * k
        position += rng.normal(0.0, math.sqrt(100.0 * 1e-4 * 0.1), 2)
        z = position + rng.normal(0.0, 0.01, 2)
        loop.add(Measurement.create("pose0_pose", "/gps", t, [0, 1], z, np.eye(2) * 1e-4))
        loop.update(t)
    assert loop.adaptation is not None
    assert loop.adaptation.process_scale > 20.0
    assert ekf.Q[0, 0] == pytest.approx(1e-4 * loop.adaptation.process_scale)


def _whiteness_scale(
    true_q: float, configured_q: float, *, jumps: bool = False, steps: int = 3000
) -> FloatArray:
    """A position random walk of variance ``true_q`` per second, fixes at 10 Hz (0.1 m, as
    reported), a filter whose position process noise is ``configured_q``: the whiteness
    estimator's process scale after each fix.  With ``jumps`` every 10 s five fixes in a row
    are 5 m off (a multipath run, which the 4-sigma gate rejects)."""
    rng = np.random.default_rng(7)
    q = np.eye(STATE_SIZE) * 1e-9
    q[0, 0] = q[1, 1] = configured_q
    ekf = Ekf(process_noise=q, initial_covariance=np.eye(STATE_SIZE) * 0.01)
    estimator = AdaptiveNoise(window=20, lower=0.01, upper=100.0, estimator="whiteness")
    loop = FusionLoop(ekf, FusionSettings(adaptive_process_noise=estimator))
    position = np.zeros(2)
    values = []
    for k in range(steps):  # 300 s
        t = 0.1 * k
        position += rng.normal(0.0, math.sqrt(true_q * 0.1), 2)
        z = position + rng.normal(0.0, 0.1, 2)
        if jumps and k % 100 >= 95:
            z = z + np.array([5.0, 0.0])
        loop.add(Measurement.create("pose0_pose", "/gps", t, [0, 1], z, np.eye(2) * 0.01, 4.0))
        loop.update(t)
        assert loop.adaptation is not None and loop.adaptation.process is not None
        values.append(loop.adaptation.process.value)
    return np.array(values)


@pytest.mark.parametrize("ratio", [0.1, 1.0, 10.0])
def test_the_whiteness_estimator_finds_the_true_process_noise(ratio: float) -> None:
    """The configured process noise 10x too large, right, 10x too small: the scale's geometric
    mean over the second half is the true ratio within 40 % (its innovations are white there)."""
    values = _whiteness_scale(1e-3, 1e-3 / ratio)
    mean = math.exp(float(np.mean(np.log(values[1500:]))))
    assert mean == pytest.approx(ratio, rel=0.4)
    assert values[-1] == pytest.approx(ratio, rel=0.4)


def test_the_whiteness_estimator_leaves_out_gated_fixes() -> None:
    """Multipath runs the gate rejects are correlated with each other; left out, they do not
    raise the scale (counted, each would add up to 1 / N to its logarithm)."""
    clean = _whiteness_scale(1e-3, 1e-2, steps=1500)
    jumpy = _whiteness_scale(1e-3, 1e-2, jumps=True, steps=1500)
    assert jumpy[-1] == pytest.approx(clean[-1], rel=0.3)
    assert jumpy[-1] < 0.5


def test_a_whiteness_step_is_clipped_and_bounded_and_the_estimator_checked() -> None:
    with pytest.raises(ConfigError, match="'estimator' parameter must be one of nis, whiteness"):
        AdaptiveNoise(estimator="mean")
    scale = NoiseScale(AdaptiveNoise(window=4, lower=0.5, upper=2.0, estimator="whiteness"))
    scale.update_correlation(5.0)  # clipped to 1: exp(1 / 4)
    assert scale.value == pytest.approx(math.exp(0.25))
    for _ in range(20):
        scale.update_correlation(-1.0)
    assert scale.value == 0.5
    scale.update_correlation(math.nan)
    assert scale.samples == 21


def _position_scale(true_q: float, configured_q: float) -> tuple[FloatArray, Ekf]:
    """A position random walk of variance ``true_q`` per second, fixes at 10 Hz (1 cm, as
    reported) and a still robot's odometry (1 cm/s, as reported) at 10 Hz, a filter whose
    position process noise is ``configured_q``: the position estimator's scale after each
    step, the filter and the number of fixes."""
    rng = np.random.default_rng(8)
    q = np.eye(STATE_SIZE) * 1e-6
    q[0, 0] = q[1, 1] = configured_q
    ekf = Ekf(process_noise=q, initial_covariance=np.eye(STATE_SIZE) * 1e-4)
    estimator = AdaptiveNoise(window=20, lower=1e-3, upper=1e3, estimator="position")
    loop = FusionLoop(ekf, FusionSettings(adaptive_process_noise=estimator))
    position = np.zeros(2)
    values = []
    for k in range(3000):  # 300 s
        t = 0.1 * k
        position += rng.normal(0.0, math.sqrt(true_q * 0.1), 2)
        z = position + rng.normal(0.0, 0.01, 2)
        loop.add(Measurement.create("pose0_pose", "/gps", t, [0, 1], z, np.eye(2) * 1e-4))
        twist = rng.normal(0.0, 0.01, 3)
        loop.add(Measurement.create("odom0_twist", "/odom", t, [VX, VY, VYAW], twist,
                                    np.eye(3) * 1e-4))  # fmt: skip
        loop.update(t)
        assert loop.adaptation is not None and loop.adaptation.process is not None
        values.append(loop.adaptation.process.value)
    return np.array(values), ekf


@pytest.mark.parametrize("ratio", [0.1, 1.0, 10.0])
def test_the_position_estimator_finds_the_true_position_process_noise(ratio: float) -> None:
    """The position's process noise 10x too large, right, 10x too small: the scale learnt from
    the fixes' NIS (the odometry's left out) has a geometric mean over the second half of the
    true ratio within 30 %, and it scales the position block of ``Q`` only."""
    values, ekf = _position_scale(1e-3, 1e-3 / ratio)
    mean = math.exp(float(np.mean(np.log(values[1500:]))))
    assert mean == pytest.approx(ratio, rel=0.3)
    last = values[-1]
    assert ekf.Q[0, 0] == pytest.approx(1e-3 / ratio * last, rel=0.02)
    assert ekf.Q[1, 1] == pytest.approx(1e-3 / ratio * last, rel=0.02)
    assert ekf.Q[VX, VX] == 1e-6 and ekf.Q[VYAW, VYAW] == 1e-6


def test_the_position_estimator_learns_from_position_sources_only() -> None:
    """Only the fused fixes move it: one update per fix, none per odometry message."""
    rng = np.random.default_rng(9)
    ekf = Ekf(process_noise=np.eye(STATE_SIZE) * 1e-3, initial_covariance=np.eye(STATE_SIZE))
    estimator = AdaptiveNoise(window=10, estimator="position")
    loop = FusionLoop(ekf, FusionSettings(adaptive_process_noise=estimator))
    for k in range(100):
        t = 0.1 * k
        twist = rng.normal(0.0, 0.3, 3)  # 30x its reported standard deviation
        loop.add(Measurement.create("odom0_twist", "/odom", t, [VX, VY, VYAW], twist,
                                    np.eye(3) * 1e-4))  # fmt: skip
        if k % 5 == 0:
            z = rng.normal(0.0, 0.1, 2)
            loop.add(Measurement.create("pose0_pose", "/gps", t, [0, 1], z, np.eye(2) * 0.01))
        loop.update(t)
    assert loop.adaptation is not None and loop.adaptation.process is not None
    assert loop.adaptation.process.samples == 20


def _kidnap(loop: FusionLoop) -> list[float]:
    """Fixes at 5 Hz and a still robot's odometry at 10 Hz; at 20 s the robot is carried
    10 m along x: the errors of x after each fix."""
    errors = []
    for k in range(240):
        t = 0.1 * k
        still = np.zeros(3)
        loop.add(Measurement.create("odom0_twist", "/odom", t, [VX, VY, VYAW], still,
                                    np.eye(3) * 1e-4))  # fmt: skip
        if k % 2 == 0:
            x = 0.0 if t < 20.0 else 10.0
            loop.add(
                Measurement.create("pose0_pose", "/gps", t, [0, 1], [x, 0.0], np.eye(2) * 0.25)
            )
        loop.update(t)
        if k % 2 == 0:
            errors.append(abs(loop.filter.x[0] - x))
    return errors


def test_a_jump_is_detected_and_the_position_covariance_inflated() -> None:
    events: list[tuple[str, str]] = []
    settings = FusionSettings(divergence=DivergenceSettings(window=10))
    loop = FusionLoop(
        _filter("ekf"), settings, on_event=lambda m, kind, text: events.append((kind, text))
    )
    errors = _kidnap(loop)
    assert loop.stats.divergences == 1
    assert events[0][0] == "divergence"
    assert "pose0_pose inconsistent with the estimate at 20.4" in events[0][1]
    assert "the covariance of x, y inflated" in events[0][1]
    fixed = _kidnap(FusionLoop(_filter("ekf"), FusionSettings()))
    back = next(i for i, e in enumerate(errors) if i > 100 and e < 1.0)
    assert back <= 104  # back within 1 m 0.8 s after the jump
    assert min(fixed[100:]) > 5.0  # where the fixed filter, 4 s after it, is still 5 m off
    assert max(errors[102:]) < 10.0


def test_a_readmission_by_the_gate_recovery_inflates_too() -> None:
    settings = FusionSettings(gate_recovery_count=3, divergence=DivergenceSettings(window=50))
    loop = FusionLoop(_filter("ekf"), settings)
    for k in range(40):
        t = 0.2 * k
        x = 0.0 if k < 30 else 10.0
        m = Measurement.create("pose0_pose", "/gps", t, [0, 1], [x, 0.0], np.eye(2) * 0.25)
        loop.add(Measurement(m.source, m.topic, t, m.packed, 6.0, (), True))
        loop.update(t)
    assert loop.stats.readmitted == 1 and loop.stats.divergences == 1
    assert abs(loop.filter.x[0] - 10.0) < 0.5


def test_without_settings_the_loop_adapts_nothing() -> None:
    loop = FusionLoop(_filter("ekf"), FusionSettings())
    assert loop.adaptation is None
