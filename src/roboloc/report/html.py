"""One self-contained HTML report: every PNG embedded as base64, no external file or script.

It knows the scenarios only through :class:`ReportSection` (what a scenario's report must offer:
its summary and its plots), so it imports nothing of :mod:`roboloc.report.demo`, which calls it.
"""

from __future__ import annotations

import base64
import html
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Protocol

from roboloc import __version__

__all__ = ["ReportSection", "embed_png", "write_html_report"]


class ReportSection(Protocol):
    """One scenario of the report (:class:`roboloc.report.demo.ScenarioReport` is one)."""

    @property
    def plots(self) -> Mapping[str, Path]:
        """PNG files by key: ``trajectory_png``, ``errors_png``, ``nees_png``."""
        ...

    def to_dict(self) -> dict[str, Any]:
        """The scenario's summary, as written to summary.json."""
        ...


_STYLE = """
body { font-family: sans-serif; margin: 2em auto; max-width: 1100px; color: #222; }
table { border-collapse: collapse; margin: 1em 0; font-size: 0.9em; }
th, td { border: 1px solid #bbb; padding: 0.3em 0.6em; text-align: right; }
th { background: #eee; } td:first-child, th:first-child { text-align: left; }
.pass { color: #1a7f37; font-weight: bold; } .fail { color: #c62828; font-weight: bold; }
img { max-width: 100%; border: 1px solid #ddd; margin: 0.5em 0; }
code { background: #f4f4f4; padding: 0 0.2em; }
"""


def embed_png(path: str | os.PathLike[str], alt: str) -> str:
    """An ``<img>`` element holding the PNG at ``path`` as a data URI."""
    data = base64.b64encode(Path(path).read_bytes()).decode("ascii")
    return f'<img alt="{html.escape(alt)}" src="data:image/png;base64,{data}">'


def _fmt(value: Any, digits: int = 3) -> str:
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.{digits}f}"
    return html.escape(str(value))


def _checks(checks: dict[str, bool]) -> str:
    items = []
    for name, ok in checks.items():
        css, word = ("pass", "PASS") if ok else ("fail", "FAIL")
        items.append(f'<span class="{css}">{word}</span> {html.escape(name.replace("_", " "))}')
    return "<br>".join(items)


def _overview(summaries: Sequence[dict[str, Any]]) -> str:
    head = (
        "<tr><th>scenario</th><th>ATE fused [m]</th><th>ATE raw odometry [m]</th>"
        "<th>final error [m]</th><th>heading RMSE [deg]</th><th>mean position NEES</th>"
        "<th>95% bounds</th><th>kidnap recovery [s]</th><th>checks</th></tr>"
    )
    rows = []
    for s in summaries:
        bounds = s["nees_position_bounds"]
        kidnap = s["kidnap"]
        rows.append(
            "<tr>"
            f'<td><a href="#{s["name"]}">{html.escape(s["name"])}</a></td>'
            f"<td>{_fmt(s['ate_rmse_fused_m'])}</td><td>{_fmt(s['ate_rmse_odometry_m'])}</td>"
            f"<td>{_fmt(s['final_error_m'])}</td><td>{_fmt(s['heading_rmse_fused_deg'], 2)}</td>"
            f"<td>{_fmt(s['nees_position_mean'], 2)}</td>"
            f"<td>{'-' if bounds is None else f'[{bounds[0]:.2f}, {bounds[1]:.2f}]'}</td>"
            f"<td>{'-' if kidnap is None else _fmt(kidnap['recovery_time_s'], 2)}</td>"
            f'<td style="text-align:left">{_checks(s["checks"])}</td>'
            "</tr>"
        )
    return f"<table>{head}{''.join(rows)}</table>"


def _nis(groups: list[dict[str, Any]]) -> str:
    """Mean NIS of the fused measurements per dof, its 95% bounds and the verdict."""
    parts = []
    for g in groups:
        if g["mean"] is None:
            continue
        lo, hi = g["bounds"]
        parts.append(
            f"{g['mean']:.2f} (dof {g['dof']}) in [{lo:.2f}, {hi:.2f}]: {html.escape(g['verdict'])}"
        )
    return "<br>".join(parts) or "-"


def _measurements(summary: dict[str, Any]) -> str:
    rows = [
        "<tr><th>topic</th><th>messages</th><th>measurements</th><th>fused</th>"
        "<th>rejected</th><th>rejected %</th><th>dropped</th>"
        "<th>mean NIS of fused (dof) in its 95% bounds</th></tr>"
    ]
    for topic, m in summary["measurements"].items():
        dropped = ", ".join(f"{k}: {v}" for k, v in m["dropped"].items()) or "-"
        rows.append(
            f"<tr><td>{html.escape(topic)}</td><td>{m['messages']}</td>"
            f"<td>{m['measurements']}</td><td>{m['fused']}</td><td>{m['rejected']}</td>"
            f"<td>{m['rejected_percent']:.2f}</td><td>{html.escape(dropped)}</td>"
            f"<td>{_nis(m['nis'])}</td></tr>"
        )
    return f"<table>{''.join(rows)}</table>"


def _section(report: ReportSection, summary: dict[str, Any]) -> str:
    name = summary["name"]
    metrics = [
        ("duration [s]", summary["duration_s"]),
        ("ATE fused, no alignment [m]", summary["ate_rmse_fused_m"]),
        ("ATE raw odometry, no alignment [m]", summary["ate_rmse_odometry_m"]),
        ("ATE fused, SE(2)-aligned [m]", summary["ate_rmse_fused_se2_aligned_m"]),
        ("ATE raw odometry, SE(2)-aligned [m]", summary["ate_rmse_odometry_se2_aligned_m"]),
        ("final position error fused / odometry [m]",
         f"{summary['final_error_m']:.3f} / {summary['final_error_odometry_m']:.3f}"),
        ("heading RMSE fused / odometry [deg]",
         f"{summary['heading_rmse_fused_deg']:.2f} / {summary['heading_rmse_odometry_deg']:.2f}"),
        ("mean position NEES (dof 2)", summary["nees_position_mean"]),
        ("its 95% bounds (N_eff samples)",
         f"[{summary['nees_position_bounds'][0]:.2f}, {summary['nees_position_bounds'][1]:.2f}]"
         f" ({summary['nees_position_effective_samples']:.0f})"),
        ("mean pose NEES (x, y, yaw; dof 3)", summary["nees_pose_mean"]),
        ("filter noise = simulator noise", summary["filter_noise_matches_simulator"]),
    ]  # fmt: skip
    for key, value in summary["rpe_translation_rmse_fused_m"].items():
        metrics.append((f"RPE per {key}, translation RMSE [m]", value))
    if summary["kidnap"] is not None:
        k = summary["kidnap"]
        metrics.append(("kidnap at [s]", k["time_s"]))
        metrics.append(("first fix after the kidnap [s]", k["first_fix_after_s"]))
        metrics.append(("back within 1 m after [s]", k["recovery_time_s"]))
    if summary.get("gps") is not None:
        g = summary["gps"]
        metrics.extend([
            ("GPS horizontal noise sigma [m]", g["sigma_xy_m"]),
            ("navsat heading / grid", f"{g['heading_source']} / {g['grid']}"),
            ("fixes / converted / fused by the map filter",
             f"{g['fixes']} / {g['converted']} / {g['fused']}"),
            ("rejected as jumps / by the gate", f"{g['jumps_rejected']} / {g['gate_rejected']}"),
            (f"fixes inside the {g['multipath_offset_m']:g} m multipath jumps / fused",
             f"{g['multipath_fixes']} / {g['multipath_fixes_fused']}"),
        ])  # fmt: skip
    rows = "".join(f"<tr><td>{html.escape(k)}</td><td>{_fmt(v)}</td></tr>" for k, v in metrics)
    images = "".join(
        embed_png(report.plots[key], f"{name} {key}")
        for key in ("trajectory_png", "errors_png", "nees_png")
        if key in report.plots
    )
    return (
        f'<h2 id="{html.escape(name)}">{html.escape(name)}</h2>'
        f"<p>{html.escape(summary['description'])}</p>"
        f"<p>{_checks(summary['checks'])}</p>"
        f"<table>{rows}</table>{_measurements(summary)}{images}"
    )


def write_html_report(
    path: str | os.PathLike[str], reports: Sequence[ReportSection], *, seed: int
) -> None:
    """Write the demo report: an overview table, then each scenario's figures and plots."""
    summaries = [r.to_dict() for r in reports]
    sections = "".join(_section(r, s) for r, s in zip(reports, summaries, strict=True))
    document = (
        "<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>"
        f"<title>roboloc demo report</title><style>{_STYLE}</style></head><body>"
        "<h1>roboloc demo: simulated robots, fused and evaluated</h1>"
        f"<p>roboloc {html.escape(__version__)}, seed {seed}. Each scenario was simulated into a "
        "ROS log, fused by <code>roboloc run</code>'s code path with its configuration from "
        "<code>examples/sim/</code>, and compared with the simulator's ground truth. ATE is the "
        "RMSE of the position error without alignment (the estimate and the truth share the map "
        "frame). The NEES bounds account for the correlation of successive samples "
        "(docs/evaluation.md).</p>"
        f"{_overview(summaries)}{sections}</body></html>\n"
    )
    Path(path).write_text(document, encoding="utf-8")
