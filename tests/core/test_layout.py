"""State layouts: names, canonical order, indices, blocks, and reading a state by name."""

from __future__ import annotations

import numpy as np
import pytest

from roboloc.core.layout import (
    MOTION_VARIABLES,
    OMNI_3D,
    OMNI_3D_ANGULAR_ACCELERATION,
    PLANAR,
    PLANAR_ACCELERATION,
    BiasState,
    StateLayout,
)
from roboloc.core.state import Gaussian
from roboloc.errors import ConfigError


def test_the_peer_layout_is_its_15_variables_in_its_order() -> None:
    assert OMNI_3D.motion == MOTION_VARIABLES[:15]
    assert OMNI_3D.size == 15
    assert OMNI_3D.index("vyaw") == 11
    np.testing.assert_array_equal(OMNI_3D.angles, [3, 4, 5])


def test_variables_are_kept_in_canonical_order_whatever_order_they_come_in() -> None:
    layout = StateLayout.create(["vyaw", "yaw", "x", "vx", "y"])
    assert layout.motion == ("x", "y", "yaw", "vx", "vyaw")
    assert layout.index("yaw") == 2
    np.testing.assert_array_equal(layout.angles, [2])


def test_planar_and_angular_acceleration_layouts() -> None:
    assert PLANAR.motion == ("x", "y", "yaw", "vx", "vy", "vyaw")
    assert PLANAR_ACCELERATION.size == 8
    assert OMNI_3D_ANGULAR_ACCELERATION.size == 18
    np.testing.assert_array_equal(
        OMNI_3D_ANGULAR_ACCELERATION.block("angular_acceleration"), [15, 16, 17]
    )
    np.testing.assert_array_equal(PLANAR.block("position"), [0, 1])
    np.testing.assert_array_equal(PLANAR.block("angular_acceleration"), [])


def test_bias_states_come_after_the_motion_variables_by_name() -> None:
    layout = PLANAR.with_biases([BiasState("range0_bias"), BiasState("odom0_yaw_rate_bias")])
    assert layout.size == 8 and layout.motion_size == 6
    assert layout.index("range0_bias") == 6
    np.testing.assert_array_equal(layout.bias_indices, [6, 7])
    assert layout.names[-1] == "odom0_yaw_rate_bias"
    assert layout.motion_layout == PLANAR


@pytest.mark.parametrize(
    ("names", "message"),
    [
        (["x", "y", "wobble"], "Unknown state variable 'wobble'"),
        (["x", "y", "yaw", "yaw"], "listed twice: yaw"),
        (["y", "yaw"], "must hold 'x'"),
        ([], "must hold 'x'.*Got nothing"),
    ],
)
def test_bad_layouts_are_config_errors(names: list[str], message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        StateLayout.create(names)


def test_a_bias_named_like_a_variable_is_refused() -> None:
    with pytest.raises(ConfigError, match="distinct names"):
        PLANAR.with_biases([BiasState("yaw")])


def test_index_of_a_missing_variable_names_the_layout() -> None:
    with pytest.raises(ConfigError, match=r"no variable 'z' \(its variables: x y yaw vx vy vyaw\)"):
        PLANAR.index("z")
    assert PLANAR.find("z") == -1
    with pytest.raises(ConfigError, match="Unknown state block 'spin'"):
        PLANAR.block("spin")


def test_a_planar_estimate_reads_as_a_3d_one_with_zeros() -> None:
    x = np.arange(1.0, 7.0)
    P = np.diag(np.arange(1.0, 7.0)) + 0.1
    estimate = Gaussian(2.0, x, P, PLANAR)
    x3, P3 = estimate.select(OMNI_3D.motion)
    assert x3.shape == (15,) and P3.shape == (15, 15)
    assert x3[OMNI_3D.index("yaw")] == 3.0
    assert x3[OMNI_3D.index("z")] == 0.0
    assert P3[OMNI_3D.index("x"), OMNI_3D.index("vyaw")] == pytest.approx(0.1)
    assert P3[OMNI_3D.index("z"), OMNI_3D.index("z")] == 0.0
    assert estimate.layout.describe() == "x y yaw vx vy vyaw"


def test_select_gives_fresh_arrays_each_call_and_a_plan_per_name_list() -> None:
    """select keeps its index plan per list of names: each call still returns its own arrays,
    equal to reading the entries one by one, for each list asked for in any order."""
    rng = np.random.default_rng(5)
    x = rng.normal(size=6)
    P = rng.normal(size=(6, 6))
    names_a = ("yaw", "z", "x", "vyaw")
    names_b = ("vx", "x")
    first_x, first_P = PLANAR.select(x, P, names_a)
    first_x[0] = 99.0
    first_P[:] = -1.0
    for names in (names_a, names_b, names_a):
        got_x, got_P = PLANAR.select(x, P, names)
        at = [PLANAR.find(n) for n in names]
        want_x = [x[i] if i >= 0 else 0.0 for i in at]
        want_P = [[P[i, j] if i >= 0 and j >= 0 else 0.0 for j in at] for i in at]
        np.testing.assert_array_equal(got_x, want_x)
        np.testing.assert_array_equal(got_P, want_P)
    only_x, zero_P = PLANAR.select(x, None, names_b)
    np.testing.assert_array_equal(only_x, [x[PLANAR.index("vx")], x[PLANAR.index("x")]])
    assert not zero_P.any()
