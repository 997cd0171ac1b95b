"""The non-holonomic constraints' pure parts: the pseudo-measurement, the heading reversal and
the sign test."""

from __future__ import annotations

import math

import numpy as np
import pytest

from roboloc.core.constraints import (
    NONHOLONOMIC_TOPIC,
    ReversalTest,
    nonholonomic_measurement,
    reverse_heading,
)
from roboloc.core.layout import OMNI_3D, PLANAR, StateLayout
from roboloc.errors import ConfigError
from roboloc.frames import matrix_from_rpy


def _random_state(layout: StateLayout, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    n = layout.size
    x = rng.normal(size=n)
    A = rng.normal(size=(n, n))
    return x, A @ A.T + np.eye(n)


def test_a_reversal_keeps_the_world_frame_motion_and_turns_the_body() -> None:
    layout = OMNI_3D
    x, P = _random_state(layout, 3)
    x[layout.index("roll")], x[layout.index("pitch")] = 0.2, -0.3
    before, P_before = x.copy(), P.copy()
    reverse_heading(x, P, layout)
    rpy = [layout.index(n) for n in ("roll", "pitch", "yaw")]
    v = layout.indices(("vx", "vy", "vz"))
    w = layout.indices(("vroll", "vpitch", "vyaw"))
    R0, R1 = matrix_from_rpy(*before[rpy]), matrix_from_rpy(*x[rpy])
    # the same orientation turned about the body's vertical axis by 180 degrees
    np.testing.assert_allclose(R1, R0 @ matrix_from_rpy(0.0, 0.0, math.pi), atol=1e-12)
    np.testing.assert_allclose(R1 @ x[v], R0 @ before[v], atol=1e-12)
    np.testing.assert_allclose(R1 @ x[w], R0 @ before[w], atol=1e-12)
    np.testing.assert_array_equal(x[:3], before[:3])
    # the covariance follows the sign flips: variances kept, cross terms of a flipped and an
    # unflipped variable negated
    np.testing.assert_allclose(np.diag(P), np.diag(P_before))
    ix, ivx = layout.index("x"), layout.index("vx")
    assert P[ix, ivx] == pytest.approx(-P_before[ix, ivx])
    assert P[ivx, layout.index("vy")] == pytest.approx(P_before[ivx, layout.index("vy")])
    # twice is the identity
    reverse_heading(x, P, layout)
    np.testing.assert_allclose(x, before, atol=1e-12)
    np.testing.assert_allclose(P, P_before, atol=1e-12)


def test_a_reversal_needs_a_heading() -> None:
    layout = StateLayout.create(("x", "y", "vx"))
    x, P = _random_state(layout, 1)
    with pytest.raises(ConfigError, match=r"A heading reversal needs yaw"):
        reverse_heading(x, P, layout)


def test_the_pseudo_measurement_holds_the_unpinned_lateral_and_vertical_speeds() -> None:
    m = nonholonomic_measurement(
        OMNI_3D, stamp=2.0, variance=1e-3, forward_speed=0.7, forward_variance=0.01
    )
    assert (m.topic, m.source, m.stamp) == (NONHOLONOMIC_TOPIC, NONHOLONOMIC_TOPIC, 2.0)
    assert m.variables(OMNI_3D) == ("vy", "vz")
    np.testing.assert_array_equal(m.z, [0.0, 0.0])
    np.testing.assert_array_equal(m.R, np.eye(2) * 1e-3)
    assert (m.forward_speed, m.forward_variance, m.threshold) == (0.7, 0.01, math.inf)
    pinned = (OMNI_3D.index("vz"),)
    planar = nonholonomic_measurement(
        OMNI_3D, stamp=2.0, variance=1e-3, forward_speed=0.7, forward_variance=0.01, pinned=pinned
    )
    assert planar.variables(OMNI_3D) == ("vy",)
    assert nonholonomic_measurement(
        PLANAR, stamp=0.0, variance=1.0, forward_speed=0.0, forward_variance=1.0
    ).variables(PLANAR) == ("vy",)
    with pytest.raises(ConfigError, match=r"The 'nonholonomic' parameter needs vy or vz"):
        nonholonomic_measurement(
            StateLayout.create(("x", "y", "yaw", "vx")),
            stamp=0.0,
            variance=1.0,
            forward_speed=0.0,
            forward_variance=1.0,
        )


def test_the_sign_test_adds_up_evidence_of_a_reversed_state() -> None:
    test = ReversalTest(20.0)
    # agreeing signs: no evidence, whatever the speeds
    assert not any(test.update(1.0, 0.01, 0.9, 0.01) for _ in range(100))
    assert test.evidence == 0.0
    # each reading against: -2 v u / (r + s) = 2 * 0.5 * 0.5 / 0.1 = 5 nats
    answers = [test.update(0.5, 0.05, -0.5, 0.05) for _ in range(5)]
    assert answers == [False, False, False, False, True]
    assert (test.evidence, test.reversals) == (0.0, 1)
    # a short disagreement is outweighed by the agreement after it
    test.update(0.5, 0.05, -0.5, 0.05)
    test.update(0.5, 0.05, 0.5, 0.05)
    assert test.evidence == 0.0
    # a reading with no variance at all, or a non-finite one, gives no evidence
    assert not test.update(1.0, 0.0, -1.0, 0.0)
    assert not test.update(math.nan, 0.1, -1.0, 0.1)
    assert test.evidence == 0.0


@pytest.mark.parametrize("threshold", [0.0, -1.0, math.inf, math.nan])
def test_the_sign_test_needs_a_positive_threshold(threshold: float) -> None:
    with pytest.raises(ConfigError, match=r"The 'nonholonomic_reversal_threshold' parameter"):
        ReversalTest(threshold)
