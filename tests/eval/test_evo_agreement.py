"""`roboloc eval` against evo's APE (translation part) on the same TUM files, to 1e-6 m.

evo is GPL-3.0 and a test-only dependency: it is imported here and nowhere in roboloc.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from roboloc.cli import main
from roboloc.frames import quaternion_from_rpy

evo_sync = pytest.importorskip("evo.core.sync", reason="evo is not installed (pip install evo)")
evo_metrics = pytest.importorskip("evo.core.metrics")
evo_file = pytest.importorskip("evo.tools.file_interface")


def _write_tum(path: Path, t: np.ndarray, xyz: np.ndarray, yaw: np.ndarray) -> None:
    lines = ["# timestamp tx ty tz qx qy qz qw"]
    for k in range(t.shape[0]):
        q = quaternion_from_rpy(0.0, 0.0, float(yaw[k]))
        values = [*xyz[k].tolist(), *q.tolist()]
        lines.append(f"{t[k]:.9f} " + " ".join(repr(float(v)) for v in values))
    path.write_text("\n".join(lines) + "\n")


@pytest.fixture
def pair(tmp_path: Path) -> tuple[Path, Path]:
    rng = np.random.default_rng(42)
    n = 600
    t_ref = 100.0 + np.arange(n) * 0.05
    s = np.arange(n) * 0.05
    ref = np.stack([8 * np.sin(0.1 * s), 4 * np.sin(0.2 * s), 0.3 * np.sin(0.05 * s)], axis=1)
    yaw = 0.1 * s
    # the estimate: a rigidly moved, noisy copy, stamps jittered by < 3 ms, some poses missing
    c, d = np.cos(0.3), np.sin(0.3)
    R = np.array([[c, -d, 0.0], [d, c, 0.0], [0.0, 0.0, 1.0]])
    est = ref @ R.T + [1.5, -0.7, 0.2] + rng.normal(0.0, 0.05, (n, 3))
    t_est = t_ref + rng.uniform(-0.003, 0.003, n)
    keep = rng.uniform(size=n) > 0.1
    ref_path, est_path = tmp_path / "ref.tum", tmp_path / "est.tum"
    _write_tum(ref_path, t_ref, ref, yaw)
    _write_tum(est_path, t_est[keep], est[keep], yaw[keep] + 0.3)
    return ref_path, est_path


def _evo_ape(ref_path: Path, est_path: Path, align: bool) -> float:
    traj_ref = evo_file.read_tum_trajectory_file(str(ref_path))
    traj_est = evo_file.read_tum_trajectory_file(str(est_path))
    traj_ref, traj_est = evo_sync.associate_trajectories(traj_ref, traj_est, max_diff=0.01)
    if align:
        traj_est.align(traj_ref, correct_scale=False)
    metric = evo_metrics.APE(evo_metrics.PoseRelation.translation_part)
    metric.process_data((traj_ref, traj_est))
    return float(metric.get_statistic(evo_metrics.StatisticsType.rmse))


@pytest.mark.parametrize(("align", "evo_align"), [("none", False), ("se3", True)])
def test_ate_agrees_with_evo_ape(
    pair: tuple[Path, Path],
    align: str,
    evo_align: bool,
    capsys: pytest.CaptureFixture[str],
) -> None:
    ref_path, est_path = pair
    code = main(["eval", "--estimate", str(est_path), "--reference", str(ref_path),
                 "--align", align, "--max-dt", "0.01", "--json"])  # fmt: skip
    assert code == 0
    ours = json.loads(capsys.readouterr().out)
    theirs = _evo_ape(ref_path, est_path, evo_align)
    assert ours["ate_rmse_m"] == pytest.approx(theirs, abs=1e-6)
    assert ours["pairs"] > 500
    if align == "none":
        assert ours["ate_rmse_m"] > 0.5  # the rigid offset is there
    else:
        assert ours["ate_rmse_m"] < 0.1  # only the noise is left
