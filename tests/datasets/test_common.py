"""The loaders' shared helpers: the motion noise derived from the odometry."""

from __future__ import annotations

import numpy as np
import pytest

from roboloc.datasets._common import NOISE_FLOOR, planar_process_noise, velocity_noise
from roboloc.errors import DataError


def test_velocity_noise_recovers_a_random_walk_density() -> None:
    rng = np.random.default_rng(7)
    density = 0.04  # (m/s)^2 per second
    dt = rng.uniform(0.05, 0.2, size=20000)
    t = np.concatenate(([0.0], np.cumsum(dt)))
    v = np.concatenate(([0.0], np.cumsum(rng.normal(0.0, np.sqrt(density * dt)))))
    assert velocity_noise(t, v) == pytest.approx(density, rel=0.05)


def test_velocity_noise_skips_repeated_stamps_and_has_a_floor() -> None:
    t = np.array([0.0, 1.0, 1.0, 2.0])
    v = np.array([0.0, 1.0, 5.0, 6.0])  # the jump at the repeated stamp is not counted
    assert velocity_noise(t, v) == pytest.approx((1.0 + 1.0) / 2.0)
    assert velocity_noise(np.arange(5.0), np.ones(5)) == NOISE_FLOOR


def test_velocity_noise_needs_two_increasing_stamps() -> None:
    with pytest.raises(DataError, match="at least two readings with increasing times"):
        velocity_noise(np.array([1.0, 1.0]), np.array([0.0, 1.0]))
    with pytest.raises(DataError, match="at least two readings"):
        velocity_noise(np.array([1.0, 2.0]), np.array([0.0]))


def test_planar_process_noise_places_the_entries() -> None:
    q = planar_process_noise(position=0.1, yaw=0.2, vx=0.3, vy=0.4, vyaw=0.5)
    assert len(q) == 15
    assert (q[0], q[1], q[5], q[6], q[7], q[11]) == (0.1, 0.1, 0.2, 0.3, 0.4, 0.5)
    assert all(q[i] == NOISE_FLOOR for i in (2, 3, 4, 8, 9, 10, 12, 13, 14))
