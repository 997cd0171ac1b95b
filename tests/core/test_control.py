"""The control term: the pure per-axis law, the control input, and the filters' hook.

The hand-worked values follow the peer's ``FilterBase::computeControlAcceleration``: error =
command - velocity; "same sign" when |error| <= |command| + 0.01 (else the set point is 0);
decelerating when |set point| < |velocity|; the gain times the error, clamped to the limit.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from roboloc.core.control import (
    CONTROL_NAMES,
    ControlInput,
    ControlSettings,
    control_acceleration,
)
from roboloc.core.ekf import Ekf, ekf_predict
from roboloc.core.filter_base import KalmanFilter
from roboloc.core.fusion import FusionLoop, FusionSettings
from roboloc.core.measurement import Measurement
from roboloc.core.motion import transition, transition_jacobian
from roboloc.core.state import STATE_NAMES, STATE_SIZE, StateIndex
from roboloc.core.ukf import Ukf, ukf_predict
from roboloc.errors import ConfigError, DataError

INDEX = {name: i for i, name in enumerate(STATE_NAMES)}
Q = np.diag([0.05, 0.05, 0.06, 0.03, 0.03, 0.06, 0.025, 0.025, 0.04, 0.01, 0.01, 0.02] + [0.01] * 3)


def law(velocity: float, command: float, limits: tuple[float, float] = (1.3, 4.5),
        gains: tuple[float, float] = (0.8, 1.0)) -> float:  # fmt: skip
    """The law with the accelerating (limit, gain) and decelerating (limit, gain) pairs."""
    return control_acceleration(
        velocity,
        command,
        acceleration_limit=limits[0],
        acceleration_gain=gains[0],
        deceleration_limit=limits[1],
        deceleration_gain=gains[1],
    )


@pytest.mark.parametrize(
    ("velocity", "command", "limits", "gains", "expected"),
    [
        # accelerating from rest: error 1, same sign, set point 1 > 0: 0.8 * 1
        (0.0, 1.0, (1.3, 4.5), (0.8, 1.0), 0.8),
        # accelerating, clamped: 0.8 * 2 = 1.6 > 1.3
        (0.0, 2.0, (1.3, 4.5), (0.8, 1.0), 1.3),
        # backwards, accelerating: error -0.5, set point -1, |-1| > 0.5: 0.8 * -0.5
        (-0.5, -1.0, (1.3, 4.5), (0.8, 1.0), -0.4),
        # slowing to a smaller command of the same sign: error -0.4 <= 0.61, set point 0.6 < 1
        (1.0, 0.6, (1.3, 4.5), (0.8, 1.0), -0.4),
        # a much smaller command: |error| 0.8 > 0.21, set point 0 -> decelerating, gain 1
        (1.0, 0.2, (1.3, 4.5), (0.8, 1.0), -0.8),
        # decelerating to a stop, clamped by the deceleration limit: 2 * -3 = -6 -> -4.5
        (3.0, 0.0, (1.3, 4.5), (0.8, 2.0), -4.5),
        # sign change: set point 0, decelerating with gain 1: -2, clamped to 1.5
        (1.0, -1.0, (1.3, 1.5), (0.8, 1.0), -1.5),
        # sign change the other way, unclamped: error 1.6, decel gain 0.5
        (-0.8, 0.8, (1.3, 4.5), (0.8, 0.5), 0.8),
        # the 0.01 margin: error 0.51 <= 0.5 + 0.01 is the same sign, accelerating
        (-0.01, 0.5, (1.3, 4.5), (0.8, 1.0), 0.8 * 0.51),
        # at the command: nothing
        (0.7, 0.7, (1.3, 4.5), (0.8, 1.0), 0.0),
        # a zero limit keeps the axis still
        (0.0, 1.0, (0.0, 0.0), (0.8, 1.0), 0.0),
    ],
)
def test_control_acceleration_hand_worked(
    velocity: float,
    command: float,
    limits: tuple[float, float],
    gains: tuple[float, float],
    expected: float,
) -> None:
    assert law(velocity, command, limits, gains) == pytest.approx(expected, abs=1e-15)


# -- the peer's template values (params/ekf_template.yaml): vx and vyaw controlled ------------
TEMPLATE = ControlSettings(
    axes=(True, False, False, False, False, True),
    timeout=0.2,
    acceleration_limits=(1.3, 0.0, 0.0, 0.0, 0.0, 3.4),
    deceleration_limits=(1.3, 0.0, 0.0, 0.0, 0.0, 4.5),
    acceleration_gains=(0.8, 0.0, 0.0, 0.0, 0.0, 0.9),
    deceleration_gains=(1.0, 0.0, 0.0, 0.0, 0.0, 1.0),
)


def _state(**values: float) -> np.ndarray:
    x = np.zeros(STATE_SIZE)
    for name, value in values.items():
        x[INDEX[name]] = value
    return x


def test_template_accelerations_and_apply() -> None:
    control = ControlInput(TEMPLATE, INDEX)
    assert control.controlled == ("vx", "vyaw")
    control.set_command([1.0, 0.3, 0.0, 0.0, 0.0, 1.0], stamp=10.0)
    x = _state(vx=0.0, vy=0.1, vyaw=0.5, ax=0.2, ay=0.05)
    # vx: 0.8 * 1 = 0.8; vyaw: error 0.5, accelerating, 0.9 * 0.5 = 0.45; vy is not controlled
    np.testing.assert_allclose(
        control.accelerations(x, 10.1), [0.8, 0, 0, 0, 0, 0.45], rtol=0, atol=1e-15
    )
    out = control.apply(x, 10.1, dt=0.1)
    np.testing.assert_allclose(out, [0.8, 0, 0, 0, 0, 0.45], rtol=0, atol=1e-15)
    assert x[INDEX["ax"]] == pytest.approx(0.8, abs=1e-15)  # set to the control acceleration
    assert x[INDEX["vyaw"]] == pytest.approx(0.545, abs=1e-15)  # += 0.45 * 0.1
    assert x[INDEX["vx"]] == 0.0 and x[INDEX["vy"]] == 0.1 and x[INDEX["ay"]] == 0.05


def test_a_stale_or_missing_command_counts_as_zero() -> None:
    control = ControlInput(dataclasses.replace(TEMPLATE, timeout=0.25), INDEX)
    x = _state(vx=1.0, vyaw=-1.0)
    # no command yet: both axes brake towards 0 (set point 0, decelerating, gain 1, limits)
    assert control.timed_out(5.0)
    np.testing.assert_allclose(control.accelerations(x, 5.0), [-1.0, 0, 0, 0, 0, 1.0])
    control.set_command([2.0, 0, 0, 0, 0, -1.0], stamp=10.0)
    assert not control.timed_out(10.24)
    # fresh: vx accelerates (0.8 * (2 - 1)), vyaw is at its command
    np.testing.assert_allclose(control.accelerations(x, 10.24), [0.8, 0, 0, 0, 0, 0.0])
    # the peer's test is reference - command time >= timeout: stale at exactly 0.25 s
    assert control.timed_out(10.25)
    np.testing.assert_allclose(control.accelerations(x, 10.25), [-1.0, 0, 0, 0, 0, 1.0])
    # a command newer than the reference time is used (the peer does the same)
    assert not control.timed_out(9.0)


def test_uncontrolled_axes_and_layouts_without_the_variables() -> None:
    settings = ControlSettings(axes=(True, True, True, True, False, True), timeout=1.0)
    planar = {"x": 0, "y": 1, "yaw": 2, "vx": 3, "vy": 4, "vyaw": 5, "ax": 6}
    control = ControlInput(settings, planar)
    # vy has no acceleration state, vz and vroll no velocity state: not controlled
    assert control.controlled == ("vx", "vyaw")
    control.set_command([1.0, 1.0, 1.0, 1.0, 1.0, 1.0], stamp=0.0)
    x = np.zeros(7)
    control.apply(x, 0.1, dt=0.1)
    np.testing.assert_allclose(x, [0, 0, 0, 0, 0, 0.1, 1.0])
    # a callable lookup works the same
    by_call = ControlInput(settings, planar.get)
    assert by_call.controlled == ("vx", "vyaw")


def test_settings_and_commands_are_validated() -> None:
    with pytest.raises(ConfigError, match=r"'axes' setting must be 6 booleans"):
        ControlSettings(axes=(True,) * 5, timeout=0.1)
    with pytest.raises(ConfigError, match=r"'timeout' setting must be a finite number >= 0"):
        ControlSettings(axes=(True,) * 6, timeout=-1.0)
    with pytest.raises(ConfigError, match=r"'acceleration_gains' setting must have 6 entries"):
        ControlSettings(axes=(True,) * 6, timeout=0.1, acceleration_gains=(1.0,) * 3)
    with pytest.raises(
        ConfigError, match=r"'deceleration_limits' setting must hold finite numbers >= 0\. "
        r"Got -1\.0 for vyaw"
    ):  # fmt: skip
        ControlSettings(axes=(True,) * 6, timeout=0.1, deceleration_limits=(1, 1, 1, 1, 1, -1))
    control = ControlInput(TEMPLATE, INDEX)
    with pytest.raises(DataError, match=r"must be 6 finite velocities"):
        control.set_command([1.0, math.nan, 0, 0, 0, 0], stamp=1.0)
    with pytest.raises(DataError, match=r"must be 6 finite velocities"):
        control.set_command([1.0, 0.0], stamp=1.0)
    with pytest.raises(DataError, match=r"command's time must be finite"):
        control.set_command([0.0] * 6, stamp=math.inf)
    assert control.command is None
    assert CONTROL_NAMES == ("vx", "vy", "vz", "vroll", "vpitch", "vyaw")


# -- the filters' hook ---------------------------------------------------------------------------
def _x0() -> np.ndarray:
    return _state(x=1.0, y=-2.0, roll=0.05, pitch=-0.1, yaw=0.7, vx=0.4, vy=0.1, vyaw=0.3,
                  vroll=0.02, vpitch=-0.01, ax=0.1)  # fmt: skip


def _filters() -> list[KalmanFilter]:
    P0 = np.eye(STATE_SIZE) * 0.01
    return [
        Ekf(process_noise=Q, initial_covariance=P0),
        Ukf(process_noise=Q, initial_covariance=P0, alpha=0.3),
    ]


@pytest.mark.parametrize("index", [0, 1], ids=["ekf", "ukf"])
def test_predict_applies_the_control_first(index: int) -> None:
    controlled, plain = _filters()[index], _filters()[index]
    for f in (controlled, plain):
        f.set_state(_x0(), np.eye(STATE_SIZE) * 0.01, stamp=1.0)
    controlled.control = ControlInput(TEMPLATE, INDEX)
    controlled.control.set_command([1.0, 0, 0, 0, 0, 1.0], stamp=1.0)
    controlled.predict_to(1.1)
    # the same as writing the control into the state, then the filter's plain prediction
    x = _x0()
    x[StateIndex.AX] = 0.8 * (1.0 - 0.4)
    x[StateIndex.VYAW] += 0.9 * (1.0 - 0.3) * 0.1
    expected = ekf_predict if index == 0 else _ukf_predict
    x_ref, P_ref = expected(x, np.eye(STATE_SIZE) * 0.01, 0.1, Q)
    np.testing.assert_allclose(controlled.x, x_ref, rtol=0, atol=1e-14)
    np.testing.assert_allclose(controlled.P, P_ref, rtol=0, atol=1e-14)
    plain.predict_to(1.1)
    assert controlled.x[StateIndex.VX] > plain.x[StateIndex.VX]  # it speeds up towards 1 m/s


def _ukf_predict(
    x: np.ndarray, P: np.ndarray, dt: float, Q: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    return ukf_predict(x, P, dt, Q, alpha=0.3)


def test_ekf_differs_from_the_peers_order_only_in_the_jacobian() -> None:
    """The peer builds the Jacobian from the state before the control; roboloc after it.

    The predicted state is the same (the transfer function depends only on the angles, which
    the control does not change); the covariance differs by terms of order a dt^2 and w dt.
    """
    x0, P0, dt = _x0(), np.eye(STATE_SIZE) * 0.01, 0.1
    control = ControlInput(TEMPLATE, INDEX)
    control.set_command([1.0, 0, 0, 0, 0, 1.0], stamp=0.0)
    peer_J = transition_jacobian(x0, dt)
    x_ctrl = x0.copy()
    control.apply(x_ctrl, 0.05, dt)
    peer_x = transition(x_ctrl, dt)
    peer_P = peer_J @ P0 @ peer_J.T + dt * Q
    ekf = Ekf(process_noise=Q, initial_covariance=P0)
    ekf.set_state(x0, P0, stamp=0.0)
    ekf.control = control
    ekf.predict_to(dt)
    np.testing.assert_allclose(ekf.x, peer_x, rtol=0, atol=1e-14)
    difference = np.abs(ekf.P - peer_P).max()
    assert 0.0 < difference < 1e-4, difference


def test_no_control_leaves_the_prediction_bit_for_bit() -> None:
    a, b = _filters()[0], _filters()[0]
    for f in (a, b):
        f.set_state(_x0(), np.eye(STATE_SIZE) * 0.01, stamp=1.0)
    a.predict_to(1.25)
    x_ref, P_ref = ekf_predict(_x0(), np.eye(STATE_SIZE) * 0.01, 0.25, Q)
    np.testing.assert_array_equal(a.x, x_ref)
    np.testing.assert_array_equal(a.P, P_ref)
    b.control = ControlInput(ControlSettings(axes=(False,) * 6, timeout=1.0), INDEX)
    b.predict_to(1.25)
    np.testing.assert_array_equal(b.x, x_ref)  # nothing controlled: nothing changes


# -- snapshots and lagged replay ------------------------------------------------------------------
def _vx(stamp: float, value: float) -> Measurement:
    return Measurement.create("twist0_twist", "/twist", stamp, [StateIndex.VX], [value], [[0.01]])


def _controlled_loop() -> FusionLoop:
    ekf = Ekf(process_noise=Q, initial_covariance=np.eye(STATE_SIZE) * 0.01)
    ekf.control = ControlInput(dataclasses.replace(TEMPLATE, timeout=10.0), INDEX)
    settings = FusionSettings(
        frequency=10.0, sensor_timeout=100.0, smooth_lagged_data=True, history_length=10.0
    )
    return FusionLoop(ekf, settings)


def _set(loop: FusionLoop, vx: float, stamp: float) -> None:
    control = loop.filter.control
    assert control is not None
    control.set_command([vx, 0, 0, 0, 0, 0], stamp)


def test_replay_uses_the_commands_the_measurements_were_fused_with() -> None:
    # in order: the late one (1.5 s) is fused at its place, with the command then in force
    ordered = _controlled_loop()
    _set(ordered, 0.5, 0.9)
    ordered.add(_vx(1.0, 0.0))
    ordered.update(1.0)
    ordered.add(_vx(1.5, 0.2))
    ordered.update(1.5)
    _set(ordered, 1.0, 1.9)
    ordered.add(_vx(2.0, 0.5))
    ordered.update(2.0)
    ordered.add(_vx(2.1, 0.6))
    _set(ordered, 2.0, 2.05)
    ordered.update(2.1)
    ordered.update(2.2)
    # lagged: the same, but the 1.5 s measurement comes last
    lagged = _controlled_loop()
    _set(lagged, 0.5, 0.9)
    lagged.add(_vx(1.0, 0.0))
    lagged.update(1.0)
    _set(lagged, 1.0, 1.9)
    lagged.add(_vx(2.0, 0.5))
    lagged.update(2.0)
    lagged.add(_vx(2.1, 0.6))
    _set(lagged, 2.0, 2.05)
    lagged.update(2.1)
    lagged.add(_vx(1.5, 0.2))
    lagged.update(2.2)
    assert lagged.stats.lagged_replayed == 1
    np.testing.assert_allclose(lagged.filter.x, ordered.filter.x, rtol=0, atol=1e-12)
    np.testing.assert_allclose(lagged.filter.P, ordered.filter.P, rtol=0, atol=1e-12)
    control = lagged.filter.control
    assert control is not None and control.command is not None
    assert control.command.stamp == 2.05  # the newest command is in force again
    # the commands matter: a replay with the newest command throughout ends elsewhere
    assert abs(lagged.filter.x[StateIndex.VX] - _replayed_with_newest()) > 1e-3


def _replayed_with_newest() -> float:
    loop = _controlled_loop()
    _set(loop, 2.0, 2.05)
    for m in (_vx(1.0, 0.0), _vx(1.5, 0.2), _vx(2.0, 0.5), _vx(2.1, 0.6)):
        loop.add(m)
    loop.update(2.2)
    return float(loop.filter.x[StateIndex.VX])


def test_snapshot_carries_the_command() -> None:
    ekf = Ekf(process_noise=Q, initial_covariance=np.eye(STATE_SIZE) * 0.01)
    assert ekf.snapshot().control is None
    ekf.control = ControlInput(TEMPLATE, INDEX)
    ekf.control.set_command([1.0, 0, 0, 0, 0, 0], 3.0)
    snapshot = ekf.snapshot()
    assert snapshot.control is ekf.control.command
    ekf.control.set_command([2.0, 0, 0, 0, 0, 0], 4.0)
    ekf.restore(snapshot)
    assert ekf.control.command is snapshot.control
