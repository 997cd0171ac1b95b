"""The innovation figures of one run: what ``roboloc tune`` minimises without references and
what ``roboloc batch`` writes per log (docs/fleet.md, "The objective").

* :func:`consistency_term`: the mean over sensors (topics) of ``|ln(mean NIS per degree of
  freedom)|`` -- 0 when every sensor's innovations are as large as the filter predicts;
* :func:`prediction_term`: the mean over topics and measured variables of ``ln(RMS
  innovation)``, the one-step prediction error in each variable's own units.

Both ``tune``'s score and ``batch``'s summary call these two functions, so a batch row shows
the very figures a trial is scored by.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

from roboloc.errors import DataError

__all__ = ["InnovationTerms", "consistency_term", "innovation_terms", "prediction_term"]


def consistency_term(nis_per_dof: Mapping[str, float]) -> float:
    """The mean over topics of ``|ln(mean NIS / dof)|``.

    Raises:
        DataError: no topic has a finite, positive mean NIS (nothing was fused).
    """
    values = [abs(math.log(v)) for v in nis_per_dof.values() if v > 0.0 and math.isfinite(v)]
    if not values:
        raise DataError("No sensor's measurement was fused, so there is no NIS to score.")
    return sum(values) / len(values)


def prediction_term(prediction_error: Mapping[str, Mapping[str, float]]) -> float:
    """The mean over topics and measured variables of ``ln(RMS innovation)`` (each in its
    variable's units): a change of configuration changes it by the mean log-ratio of the
    prediction errors, so it is unit-free in comparisons; 0 without innovations."""
    values = [
        math.log(v)
        for per_variable in prediction_error.values()
        for v in per_variable.values()
        if v > 0.0 and math.isfinite(v)
    ]
    return sum(values) / len(values) if values else 0.0


@dataclass(frozen=True, kw_only=True)
class InnovationTerms:
    """A run's two innovation terms; ``consistency`` is None when nothing was fused."""

    consistency: float | None
    prediction: float

    @property
    def score(self) -> float | None:
        """Their sum: a log's score in ``roboloc tune`` without a reference."""
        return None if self.consistency is None else self.consistency + self.prediction


def innovation_terms(
    nis_per_dof: Mapping[str, float], prediction_error: Mapping[str, Mapping[str, float]]
) -> InnovationTerms:
    """Both terms of a run; no fused NIS gives ``consistency`` None, not an error."""
    try:
        consistency: float | None = consistency_term(nis_per_dof)
    except DataError:
        consistency = None
    return InnovationTerms(consistency=consistency, prediction=prediction_term(prediction_error))
