"""The spin_up scenario: a state with angular acceleration tracks a ramping yaw rate better."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from roboloc.config import load_filter_config
from roboloc.core.layout import OMNI_3D
from roboloc.eval import signal_rmse
from roboloc.localize.runner import run_log
from roboloc.sim import simulate, write_log
from roboloc.sim.scenarios import spin_up_scenario

ROOT = Path(__file__).resolve().parents[2]


def test_the_yaw_rate_ramps_at_the_scenarios_angular_acceleration() -> None:
    truth = spin_up_scenario(0.4).truth(np.random.default_rng(0))
    assert np.max(np.abs(truth.dwz)) == pytest.approx(0.4, rel=1e-6)
    assert truth.wz.max() == pytest.approx(1.5, rel=0.01)
    assert truth.wz.min() == pytest.approx(-1.5, rel=0.01)


@pytest.mark.parametrize(("accel", "seed"), [(0.1, 5), (0.6, 6)])
def test_angular_acceleration_tracks_the_yaw_rate_better(
    tmp_path: Path, accel: float, seed: int
) -> None:
    """Ramp rates and seeds other than the one the example's noise was chosen on."""
    run = simulate(spin_up_scenario(accel), np.random.default_rng(seed))
    log = tmp_path / "spin_up.bag"
    write_log(log, run)
    rmse = {}
    for name, path in (
        ("peer", ROOT / "examples" / "angular_acceleration" / "spin_up_peer.yaml"),
        ("ayaw", ROOT / "examples" / "sim" / "spin_up.yaml"),
    ):
        config = load_filter_config(path)
        assert config.layout.has("ayaw") == (name == "ayaw")
        assert (config.layout == OMNI_3D) == (name == "peer")
        result = run_log(config, log)
        t = np.array([e.stamp for e in result.estimates]) - run.start_ns * 1e-9
        rate = np.array([e.select(("vyaw",))[0][0] for e in result.estimates])
        rmse[name] = signal_rmse(t, rate, run.truth.t, run.truth.wz)
    assert rmse["ayaw"] < 0.9 * rmse["peer"], rmse
