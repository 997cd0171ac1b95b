"""Fleet scale (docs/fleet.md): :func:`batch` runs one configuration over many logs and
:func:`tune` searches noise parameters over them, both as tasks on Dask's ``distributed``.

The engine, optuna and the progress bar are the optional extra ``fleet``
(``pip install 'roboloc[fleet]'``), imported only when a function here runs.
"""

from __future__ import annotations

from roboloc.fleet.batch import BatchResult, LogRow, batch
from roboloc.fleet.tune import TuneResult, tune

__all__ = ["BatchResult", "LogRow", "TuneResult", "batch", "tune"]
