"""The batch summaries: ``summary.csv``, ``summary.json`` and a self-contained ``summary.html``
(a table sortable by any column, a plot per log embedded as PNG)."""

from __future__ import annotations

import csv
import html
import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from roboloc import __version__
from roboloc.peer import PEER_VARIABLES
from roboloc.report.html import embed_png

from .batch import LogRow

__all__ = ["write_summaries"]

_COUNTS = ("read", "fused", "rejected", "dropped")
_SCORES = ("ate_rmse_m", "final_error_m", "nees_position_mean")
#: roboloc tune's two innovation terms (the same functions, :mod:`._objective`)
_TERMS = ("nis_consistency", "prediction_log_rms")


def _topics(rows: Sequence[LogRow]) -> list[str]:
    return sorted({t for r in rows for t in (*r.topics, *r.nis_per_dof, *r.prediction_error)})


def _variables(rows: Sequence[LogRow], topic: str) -> list[str]:
    """The measured variables of a topic's prediction error, in state order."""
    keys = {k for r in rows for k in r.prediction_error.get(topic, {})}
    return sorted(keys, key=lambda k: (not k.isdigit(), int(k) if k.isdigit() else 0, k))


def _variable_name(key: str) -> str:
    """A state index as the peer's variable name (``6`` -> ``vx``); a model's row as is."""
    return PEER_VARIABLES[int(key)] if key.isdigit() and int(key) < len(PEER_VARIABLES) else key


Layout = list[tuple[str, list[str]]]
"""The table's topics, each with its measured variables."""


def _layout(rows: Sequence[LogRow]) -> Layout:
    return [(t, _variables(rows, t)) for t in _topics(rows)]


def _columns(layout: Layout) -> list[str]:
    columns = ["name", "status", *_SCORES, *_TERMS, "estimates", "wall_s", "final_x_m"]
    columns.append("final_y_m")
    for t, variables in layout:
        columns += [f"{t} {c}" for c in _COUNTS]
        columns.append(f"{t} nis_per_dof")
        columns += [f"{t} rms_innovation {_variable_name(k)}" for k in variables]
    return [*columns, "worker", "log", "reference", "error"]


def _values(row: LogRow, layout: Layout) -> list[Any]:
    values: list[Any] = [row.name, "ok" if row.ok else row.error_kind]
    values += [getattr(row, s) for s in (*_SCORES, *_TERMS)]
    values += [row.estimates, row.wall_s, row.final_x_m, row.final_y_m]
    for t, variables in layout:
        counts = row.topics.get(t, {})
        values += [counts.get(c) for c in _COUNTS]
        values.append(row.nis_per_dof.get(t))
        errors = row.prediction_error.get(t, {})
        values += [errors.get(k) for k in variables]
    return [*values, row.worker, row.log, row.reference, row.error]


def _clean(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _cell(value: Any) -> str:
    if value is None:
        return '<td data-v="">-</td>'
    if isinstance(value, float):
        return f'<td data-v="{value!r}">{value:.3f}</td>'
    if isinstance(value, int):
        return f'<td data-v="{value}">{value}</td>'
    text = html.escape(str(value))
    return f'<td data-v="{text}">{text}</td>'


_SCRIPT = """
function sortBy(th) {
  const table = th.closest('table'), body = table.tBodies[0];
  const k = Array.from(th.parentNode.children).indexOf(th);
  const up = th.dataset.dir !== 'up'; th.dataset.dir = up ? 'up' : 'down';
  const key = r => r.children[k].dataset.v;
  const rows = Array.from(body.rows).sort((a, b) => {
    const x = key(a), y = key(b), nx = parseFloat(x), ny = parseFloat(y);
    const c = (!isNaN(nx) && !isNaN(ny)) ? nx - ny : x.localeCompare(y);
    return up ? c : -c;
  });
  rows.forEach(r => body.appendChild(r));
}
"""

_STYLE = """
body { font-family: sans-serif; margin: 2em; color: #222; }
table { border-collapse: collapse; font-size: 0.85em; }
th, td { border: 1px solid #bbb; padding: 0.25em 0.5em; text-align: right; }
th { background: #eee; cursor: pointer; } td:first-child { text-align: left; }
tr.failed td { background: #fde7e7; }
.plots { display: flex; flex-wrap: wrap; gap: 1em; } figure { margin: 0; }
"""


def _html(rows: Sequence[LogRow], config_source: str) -> str:
    layout = _layout(rows)
    columns = _columns(layout)
    head = "".join(f'<th onclick="sortBy(this)">{html.escape(c)}</th>' for c in columns)
    body = []
    for row in rows:
        cells = "".join(_cell(_clean(v)) for v in _values(row, layout))
        body.append(f'<tr class="{"ok" if row.ok else "failed"}">{cells}</tr>')
    plots = []
    for row in rows:
        if row.plot and Path(row.plot).is_file():
            plots.append(
                f"<figure>{embed_png(row.plot, row.name)}"
                f"<figcaption>{html.escape(row.name)}</figcaption></figure>"
            )
    failed = sum(1 for r in rows if not r.ok)
    return (
        "<!DOCTYPE html><html><head><meta charset='utf-8'><title>roboloc batch</title>"
        f"<style>{_STYLE}</style><script>{_SCRIPT}</script></head><body>"
        f"<h1>roboloc batch</h1><p>{len(rows)} logs, {failed} failed; configuration "
        f"<code>{html.escape(config_source)}</code>; roboloc {__version__}. Click a column "
        "header to sort.</p>"
        f"<table><thead><tr>{head}</tr></thead><tbody>{''.join(body)}</tbody></table>"
        f"<h2>Trajectories</h2><div class='plots'>{''.join(plots)}</div></body></html>"
    )


def write_summaries(
    out_dir: Path, rows: Sequence[LogRow], *, config_source: str
) -> tuple[Path, Path, Path]:
    """``summary.csv`` (a row per log; columns per topic: its counts, mean NIS per dof and
    RMS innovation per measured variable), ``summary.json`` (the rows as objects) and
    ``summary.html`` in ``out_dir``; their paths."""
    csv_path = out_dir / "summary.csv"
    layout = _layout(rows)
    with csv_path.open("w", newline="", encoding="utf-8") as f:
        writer = csv.writer(f)
        writer.writerow(_columns(layout))
        for row in rows:
            writer.writerow(["" if v is None else v for v in map(_clean, _values(row, layout))])
    json_path = out_dir / "summary.json"
    document = {
        "config": config_source,
        "logs": len(rows),
        "failed": sum(1 for r in rows if not r.ok),
        "rows": [{k: _clean(v) for k, v in r.to_dict().items()} for r in rows],
    }
    json_path.write_text(json.dumps(document, indent=2, allow_nan=False) + "\n", encoding="utf-8")
    html_path = out_dir / "summary.html"
    html_path.write_text(_html(rows, config_source), encoding="utf-8")
    return csv_path, json_path, html_path
