"""Plain-text tables for the terminal: the demo's per-scenario figures and one evaluation."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

__all__ = ["adaptive_table", "demo_table", "evaluation_table", "format_table", "smoothing_table"]


def format_table(rows: Sequence[Sequence[str]], *, right: Sequence[bool] | None = None) -> str:
    """Columns padded to their widest cell; ``right[i]`` right-aligns column ``i``."""
    if not rows:
        return ""
    columns = len(rows[0])
    widths = [max(len(row[i]) for row in rows) for i in range(columns)]
    align = list(right) if right is not None else [i > 0 for i in range(columns)]
    lines = []
    for k, row in enumerate(rows):
        cells = [
            row[i].rjust(widths[i]) if align[i] else row[i].ljust(widths[i]) for i in range(columns)
        ]
        lines.append("  ".join(cells).rstrip())
        if k == 0:
            lines.append("  ".join("-" * w for w in widths))
    return "\n".join(lines)


def _number(value: Any, digits: int = 3) -> str:
    if value is None:
        return "-"
    return f"{float(value):.{digits}f}"


def demo_table(summaries: Sequence[dict[str, Any]]) -> str:
    """The demo's summary, one row per scenario (from ``ScenarioReport.to_dict``)."""
    rows = [
        [
            "scenario",
            "ATE fused [m]",
            "ATE odom [m]",
            "final [m]",
            "heading [deg]",
            "NEES pos",
            "95% bounds",
            "kidnap recovery [s]",
            "mean NIS / dof",
            "checks",
        ]
    ]
    for s in summaries:
        bounds = s["nees_position_bounds"]
        kidnap = s["kidnap"]
        checks = s["checks"]
        failed = [name for name, ok in checks.items() if not ok]
        rows.append(
            [
                s["name"],
                _number(s["ate_rmse_fused_m"]),
                _number(s["ate_rmse_odometry_m"]),
                _number(s["final_error_m"]),
                _number(s["heading_rmse_fused_deg"], 2),
                _number(s["nees_position_mean"], 2),
                "-" if bounds is None else f"[{bounds[0]:.2f}, {bounds[1]:.2f}]",
                "-" if kidnap is None else _number(kidnap["recovery_time_s"], 2),
                _nis_text(s.get("measurements", {})),
                f"{len(checks) - len(failed)}/{len(checks)} pass"
                + ("" if not failed else " (FAILED: " + ", ".join(failed) + ")"),
            ]
        )
    return format_table(rows, right=[False, *([True] * 7), False, False])


def smoothing_table(summaries: Sequence[dict[str, Any]]) -> str:
    """The filter beside ``roboloc smooth``'s methods, one row per smoothed scenario: ATE RMSE,
    max error and mean position NEES of each, and RTS's ATE as a fraction of the filter's."""
    methods = ("filter", "rts", "batch")
    names = {"filter": "filter", "rts": "RTS", "batch": "batch"}
    header = ["scenario"]
    for what in ("ATE", "max"):
        header += [f"{what} {names[m]} [m]" for m in methods]
    header += [f"NEES {names[m]}" for m in methods] + ["RTS / filter"]
    rows = [header]
    for s in summaries:
        smoothed = s.get("smoothing")
        if not smoothed:
            continue
        row = [s["name"]]
        for key, digits in (("ate_rmse_m", 3), ("ate_max_m", 3), ("nees_position_mean", 2)):
            row += [_number(smoothed.get(m, {}).get(key), digits) for m in methods]
        ratio = smoothed["rts"]["ate_rmse_m"] / smoothed["filter"]["ate_rmse_m"]
        row.append(f"{ratio:.2f}x")
        rows.append(row)
    if len(rows) == 1:
        return ""
    return format_table(rows)


def adaptive_table(summaries: Sequence[dict[str, Any]]) -> str:
    """Each scenario fused with fixed noise (its shipped config) and with the demo's adaptive
    setting (docs/adaptive.md), side by side: NEES against its bounds, ATE, kidnap recovery;
    then how many scenarios each puts inside the bounds."""
    rows = [
        [
            "scenario",
            "NEES fixed",
            "NEES adaptive",
            "95% bounds (adaptive)",
            "ATE fixed [m]",
            "ATE adaptive [m]",
            "ATE change",
            "kidnap recovery fixed / adaptive [s]",
            "divergences",
        ]
    ]
    inside = {"fixed": 0, "adaptive": 0}
    for s in summaries:
        adaptive = s.get("adaptive")
        if not adaptive:
            continue
        fixed_bounds = s["nees_position_bounds"]
        bounds = adaptive["nees_position_bounds"]
        fixed_nees = s["nees_position_mean"]
        if fixed_bounds is not None and fixed_bounds[0] <= fixed_nees <= fixed_bounds[1]:
            inside["fixed"] += 1
        if adaptive["nees_position_within"]:
            inside["adaptive"] += 1
        kidnap = s["kidnap"]
        change = adaptive["ate_rmse_m"] / s["ate_rmse_fused_m"] - 1.0
        rows.append(
            [
                s["name"],
                _number(fixed_nees, 2),
                _number(adaptive["nees_position_mean"], 2)
                + (" in" if adaptive["nees_position_within"] else ""),
                "-" if bounds is None else f"[{bounds[0]:.2f}, {bounds[1]:.2f}]",
                _number(s["ate_rmse_fused_m"]),
                _number(adaptive["ate_rmse_m"]),
                f"{100.0 * change:+.1f} %",
                "-"
                if kidnap is None
                else f"{_number(kidnap['recovery_time_s'], 2)} / "
                f"{_number(adaptive['kidnap_recovery_time_s'], 2)}",
                str(adaptive["divergences"]),
            ]
        )
    if len(rows) == 1:
        return ""
    n = len(rows) - 1
    table = format_table(rows, right=[False, *([True] * 8)])
    return (
        f"{table}\nNEES inside its 95 % bounds: {inside['adaptive']} of {n} scenarios with the "
        f"adaptive setting, {inside['fixed']} of {n} with fixed noise"
    )


def _nis_text(measurements: dict[str, Any]) -> str:
    """``topic mean/dof`` of every sensor's NIS groups (topic without its leading ``/``)."""
    parts = [
        f"{topic.lstrip('/')} {group['mean']:.2f}/{group['dof']}"
        for topic, stats in measurements.items()
        for group in stats.get("nis", ())
        if group.get("mean") is not None
    ]
    return ", ".join(parts) or "-"


def evaluation_table(result: dict[str, Any]) -> str:
    """One evaluation (``Evaluation.to_dict``) as name / value lines."""
    rows = [
        ["metric", "value"],
        ["pairs", str(result["pairs"])],
        ["alignment", result["align"]],
        ["ATE RMSE [m]", _number(result["ate_rmse_m"], 6)],
        ["ATE mean / median / max [m]",
         " / ".join(_number(result[k], 4) for k in ("ate_mean_m", "ate_median_m", "ate_max_m"))],
        ["final position error [m]", _number(result["final_error_m"], 4)],
        ["rotation RMSE [deg]", _number(result.get("rotation_rmse_deg"), 3)],
        ["heading RMSE [deg]", _number(result["heading_rmse_deg"], 3)],
        ["inclination RMSE [deg]", _number(result.get("inclination_rmse_deg"), 3)],
    ]  # fmt: skip
    for r in result["rpe"]:
        rows.append(
            [
                f"RPE per {r['delta']:g} {r['unit']} (trans RMSE [m] / rot RMSE [deg])",
                f"{r['translation_rmse_m']:.4f} / {_number(r['rotation_rmse_deg'])}",
            ]
        )
    for key, label in (("nees_position", "position NEES"), ("nees_pose", "pose NEES")):
        test = result[key]
        if test is not None:
            lo, hi = test["bounds"]
            rows.append(
                [
                    f"{label} mean (dof {test['dof']}, N_eff {test['effective_samples']:.0f})",
                    f"{test['mean']:.3f} in [{lo:.3f}, {hi:.3f}]? {test['verdict']}",
                ]
            )
    return format_table(rows, right=[False, False])
