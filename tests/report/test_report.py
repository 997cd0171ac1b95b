"""The demo command end to end (one scenario), the HTML report, tables and `roboloc eval`."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from roboloc.cli import EXIT_CONFIG, EXIT_DATA, main
from roboloc.report.table import adaptive_table, demo_table, format_table, smoothing_table

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def demo_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("demo")
    assert main(["demo", "--scenario", "kidnap", "--out", str(out), "--quiet"]) == 0
    return out


def test_demo_writes_summary_report_and_plots(demo_dir: Path) -> None:
    summary = json.loads((demo_dir / "summary.json").read_text())
    assert isinstance(summary, list) and len(summary) == 1
    (kidnap,) = summary
    for key in ("name", "ate_rmse_fused_m", "ate_rmse_odometry_m", "final_error_m",
                "nees_position_mean"):  # fmt: skip
        assert kidnap[key] is not None
    assert kidnap["name"] == "kidnap"
    assert kidnap["ate_rmse_fused_m"] < kidnap["ate_rmse_odometry_m"]
    assert kidnap["kidnap"]["first_fix_after_s"] >= kidnap["kidnap"]["time_s"]
    assert set(kidnap["checks"]) == {"fused_ate_at_most_half_odometry",
                                     "kidnap_recovered_within_10s"}  # fmt: skip
    assert kidnap["measurements"]["/gps/pose"]["messages"] > 300
    # NIS per sensor: position fixes in two_d_mode have 2 degrees of freedom, wheel odometry 3
    (gps_nis,) = kidnap["measurements"]["/gps/pose"]["nis"]
    (odom_nis,) = kidnap["measurements"]["/wheel/odom"]["nis"]
    assert (gps_nis["dof"], odom_nis["dof"]) == (2, 3)
    lower, upper = gps_nis["bounds"]
    assert lower < 2.0 < upper and gps_nis["samples"] > 300 and gps_nis["mean"] > 0.0
    assert gps_nis["verdict"] in ("consistent", "overconfident", "underconfident")
    # the terminal table shows the same NIS means
    table = demo_table(summary)
    assert f"gps/pose {gps_nis['mean']:.2f}/2" in table
    assert f"wheel/odom {odom_nis['mean']:.2f}/3" in table
    # the smoothed rows: roboloc smooth with each method over the same log, evaluated alike
    smoothing = kidnap["smoothing"]
    assert set(smoothing) == {"filter", "rts", "batch"}
    assert smoothing["filter"]["ate_rmse_m"] == kidnap["ate_rmse_fused_m"]
    assert smoothing["rts"]["ate_rmse_m"] <= 0.85 * smoothing["filter"]["ate_rmse_m"]
    assert smoothing["batch"]["ate_max_m"] < smoothing["filter"]["ate_max_m"]
    rows = smoothing_table(summary).splitlines()
    assert rows[0].split()[:4] == ["scenario", "ATE", "filter", "[m]"] and len(rows) == 3
    ratio = smoothing["rts"]["ate_rmse_m"] / smoothing["filter"]["ate_rmse_m"]
    assert rows[2].startswith("kidnap") and rows[2].endswith(f"{ratio:.2f}x")
    assert f"{smoothing['batch']['ate_rmse_m']:.3f}" in rows[2]
    for name in ("trajectory.png", "errors.png", "nees.png", "kidnap.bag", "fused.bag",
                 "fused.tum", "smoothed_rts.bag", "smoothed_batch.bag"):  # fmt: skip
        assert (demo_dir / "kidnap" / name).stat().st_size > 1000
    for name in ("trajectory.png", "errors.png", "nees.png"):
        assert (demo_dir / "kidnap" / name).read_bytes()[:8] == PNG_SIGNATURE


def test_demo_fuses_each_log_again_with_adaptive_noise(demo_dir: Path) -> None:
    """Issue 18: the adaptive setting beside the fixed noise; the kidnap comes back at most as
    late as with fixed noise (2.28 s in the README)."""
    (kidnap,) = json.loads((demo_dir / "summary.json").read_text())
    adaptive = kidnap["adaptive"]
    assert adaptive["ate_rmse_m"] > 0.0 and adaptive["divergences"] >= 1
    assert adaptive["kidnap_recovery_time_s"] <= kidnap["kidnap"]["recovery_time_s"]
    assert adaptive["nees_position_mean"] < kidnap["nees_position_mean"]
    lines = adaptive_table([kidnap]).splitlines()
    assert lines[0].split()[:3] == ["scenario", "NEES", "fixed"]
    assert f"{kidnap['nees_position_mean']:.2f}" in lines[2]
    assert f"{adaptive['nees_position_mean']:.2f}" in lines[2]
    assert lines[-1].startswith("NEES inside its 95 % bounds: ")
    assert (demo_dir / "kidnap" / "adaptive.bag").stat().st_size > 1000


def _summary(name: str, nees: float, adaptive_nees: float, kidnap: bool) -> dict[str, object]:
    return {
        "name": name,
        "nees_position_mean": nees,
        "nees_position_bounds": [1.5, 2.5],
        "ate_rmse_fused_m": 0.2,
        "kidnap": {"recovery_time_s": 2.28} if kidnap else None,
        "adaptive": {
            "nees_position_mean": adaptive_nees,
            "nees_position_bounds": [1.4, 2.6],
            "nees_position_within": 1.4 <= adaptive_nees <= 2.6,
            "ate_rmse_m": 0.19,
            "kidnap_recovery_time_s": 0.68 if kidnap else None,
            "divergences": 3,
        },
    }


def test_adaptive_table_counts_the_scenarios_inside_their_bounds() -> None:
    rows = [_summary("a", 2.0, 1.3, False), _summary("kidnap", 14.8, 2.0, True)]
    lines = adaptive_table(rows).splitlines()
    assert len(lines) == 5
    assert lines[2].split()[:4] == ["a", "2.00", "1.30", "[1.40,"]
    assert "-5.0 %" in lines[2] and "2.28 / 0.68" in lines[3] and "2.00 in" in lines[3]
    assert lines[4] == (
        "NEES inside its 95 % bounds: 1 of 2 scenarios with the adaptive setting, 1 of 2 with "
        "fixed noise"
    )
    assert adaptive_table([{**rows[0], "adaptive": None}]) == ""


def test_html_report_is_self_contained(demo_dir: Path) -> None:
    text = (demo_dir / "report.html").read_text()
    images = re.findall(r'<img alt="[^"]*" src="data:image/png;base64,', text)
    assert len(images) == 3
    assert "mean NIS of fused (dof)" in text and "(dof 2) in [" in text
    # nothing is loaded from elsewhere
    assert not re.search(r'(src|href)="(https?:|file:|/)', text)
    assert "<script" not in text
    assert "kidnap" in text and "PASS" in text


def test_demo_does_not_import_pyplot_before_drawing() -> None:
    code = (
        "import sys, roboloc.report.demo, roboloc.eval, roboloc.commands.demo;"
        "print('matplotlib' in sys.modules)"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                            check=True)  # fmt: skip
    assert result.stdout.strip() == "False"


def test_eval_core_does_not_import_plotting_or_evo() -> None:
    code = (
        "import sys, roboloc.eval;"
        "print(sorted(m for m in sys.modules if m.split('.')[0] in ('matplotlib', 'evo')))"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                            check=True)  # fmt: skip
    assert result.stdout.strip() == "[]"


def test_no_roboloc_module_imports_evo() -> None:
    src = Path(__file__).resolve().parents[2] / "src" / "roboloc"
    offenders = [
        p for p in src.rglob("*.py") if re.search(r"^\s*(import|from)\s+evo\b", p.read_text(), re.M)
    ]
    assert offenders == []


def test_demo_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["demo", "--scenario", "nope", "--out", str(tmp_path)]) == EXIT_CONFIG
    assert "Unknown scenario 'nope'" in capsys.readouterr().err
    empty = tmp_path / "configs"
    empty.mkdir()
    code = main(["demo", "--scenario", "kidnap", "--out", str(tmp_path), "--config-dir",
                 str(empty)])  # fmt: skip
    assert code == EXIT_CONFIG
    assert "kidnap.yaml" in capsys.readouterr().err


def test_eval_command_table_and_errors(demo_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    est = demo_dir / "kidnap" / "fused.bag"
    ref = demo_dir / "kidnap" / "kidnap.bag"
    args = ["eval", "--estimate", str(est), "--estimate-topic", "/odometry/filtered",
            "--reference", str(ref), "--reference-topic", "/ground_truth/odom",
            "--max-dt", "0.005"]  # fmt: skip
    assert main(args) == 0
    table = capsys.readouterr().out
    assert "ATE RMSE [m]" in table and "position NEES" in table
    summary = json.loads((demo_dir / "summary.json").read_text())[0]
    shown = float(re.search(r"ATE RMSE \[m\]\s+([0-9.]+)", table).group(1))  # type: ignore[union-attr]
    assert shown == pytest.approx(summary["ate_rmse_fused_m"], abs=1e-6)
    assert main(["eval", "--estimate", str(demo_dir / "x.tum"), "--reference", str(ref)]) == (
        EXIT_DATA
    )
    assert "does not exist" in capsys.readouterr().err
    # a log with several pose topics needs the topic named
    assert main(["eval", "--estimate", str(est), "--reference", str(ref)]) == EXIT_DATA
    assert "name the topic" in capsys.readouterr().err
    # a reference of positions only: no heading error, no pose NEES, RPE without rotation
    plots = demo_dir / "eval_plots"
    args += ["--positions-only", "--plots", str(plots), "--json"]
    assert main(args) == 0
    for name in ("trajectory.png", "errors.png", "nees.png"):
        assert (plots / name).read_bytes()[:8] == PNG_SIGNATURE
    result = json.loads(capsys.readouterr().out)
    assert result["heading_rmse_deg"] is None and result["nees_pose"] is None
    assert result["nees_position"] is not None
    assert all(r["rotation_rmse_deg"] is None for r in result["rpe"])
    assert main(args[:-1]) == 0
    table = capsys.readouterr().out
    blocked = demo_dir / "a_file"
    blocked.write_text("x")
    assert main([*args[:-3], "--plots", str(blocked)]) == EXIT_DATA
    assert "Cannot create the plot folder" in capsys.readouterr().err
    assert re.search(r"heading RMSE \[deg\]\s+-", table)


def test_format_table() -> None:
    text = format_table([["a", "bb"], ["ccc", "1"]])
    assert text.splitlines() == ["a    bb", "---  --", "ccc   1"]
    assert format_table([]) == ""
