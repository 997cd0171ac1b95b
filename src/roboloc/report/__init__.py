"""Reports of evaluations: PNG plots, a self-contained HTML page, terminal tables, summary.json.

matplotlib is imported only when a plot is drawn (Agg backend, no display needed).
:func:`roboloc.report.demo.run_demo` is what ``roboloc demo`` runs.
"""

from __future__ import annotations

__all__: list[str] = []
