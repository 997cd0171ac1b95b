"""A planar state layout instead of two_d_mode's pinned 3D variables: the same estimate.

The shipped gradual_turns configuration runs the peer's 15 variables with ``two_d_mode``; with
``state_variables: [x, y, yaw, vx, vy, vyaw, ax, ay]`` the filter carries 8 variables and pins
nothing.  Both must give the same trajectory.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from roboloc.config import load_filter_config
from roboloc.core.layout import OMNI_3D, PLANAR_ACCELERATION
from roboloc.localize.runner import run_log
from roboloc.sim import get_scenario, simulate, write_log

CONFIGS = Path(__file__).resolve().parents[1] / "examples" / "sim"
PLANAR8 = "[x, y, yaw, vx, vy, vyaw, ax, ay]"


def _planar_config(tmp_path: Path, name: str) -> Path:
    text = (CONFIGS / f"{name}.yaml").read_text(encoding="utf-8")
    marker = "    two_d_mode: true\n"
    assert marker in text
    planar = text.replace(marker, marker + f"    state_variables: {PLANAR8}\n")
    path = tmp_path / f"{name}_planar.yaml"
    path.write_text(planar, encoding="utf-8")
    return path


@pytest.mark.parametrize("filter_type", ["ekf", "ukf"])
@pytest.mark.parametrize("name", ["gradual_turns", "figure_eight"])
def test_planar_layout_gives_the_two_d_mode_estimate(
    tmp_path: Path, name: str, filter_type: str
) -> None:
    log = tmp_path / f"{name}.bag"
    write_log(log, simulate(get_scenario(name), np.random.default_rng(1)))
    peer = load_filter_config(CONFIGS / f"{name}.yaml")
    planar = load_filter_config(_planar_config(tmp_path, name))
    if filter_type == "ukf":
        import dataclasses

        peer = dataclasses.replace(peer, filter_type="ukf")
        planar = dataclasses.replace(planar, filter_type="ukf")
    assert peer.layout == OMNI_3D and planar.layout == PLANAR_ACCELERATION
    a = run_log(peer, log)
    b = run_log(planar, log)
    assert len(a.estimates) == len(b.estimates) > 100
    assert a.topics.keys() == b.topics.keys()
    for topic, stats in a.topics.items():
        assert stats.fused == b.topics[topic].fused, topic
    names = ("x", "y", "yaw", "vx", "vyaw")
    xa = np.array([e.select(names)[0] for e in a.estimates])
    xb = np.array([e.select(names)[0] for e in b.estimates])
    worst = np.abs(xa - xb).max(axis=0)
    assert worst[0] < 1e-6 and worst[1] < 1e-6, worst  # metres
    assert worst[2] < 1e-6, worst  # radians
    # the planar filter's covariance of x, y agrees too (the pinned variables add nothing)
    Pa = a.estimates[-1].select(("x", "y"))[1]
    Pb = b.estimates[-1].select(("x", "y"))[1]
    np.testing.assert_allclose(Pb, Pa, rtol=1e-5, atol=1e-12)
