"""Loaders that turn public datasets into roboloc logs, truth, maps and configurations.

One module per dataset; each ``convert_*`` function writes an output folder (see
:mod:`roboloc.datasets._common`) and returns a :class:`Conversion`.  docs/datasets.md describes
every dataset's quirks and what the loader does about them.
"""

from __future__ import annotations

from roboloc.datasets._common import Conversion
from roboloc.datasets.broad import convert_broad
from roboloc.datasets.labyrinth import convert_labyrinth
from roboloc.datasets.mrclam import convert_mrclam
from roboloc.datasets.plaza import convert_plaza

__all__ = ["Conversion", "convert_broad", "convert_labyrinth", "convert_mrclam", "convert_plaza"]
