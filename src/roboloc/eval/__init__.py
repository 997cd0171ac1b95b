"""Evaluation against ground truth: pure metric functions and trajectory readers.

Nothing here imports plotting; :mod:`roboloc.report` draws the results.  See docs/evaluation.md.

* :mod:`roboloc.eval.trajectory` -- the :class:`Trajectory` record;
* :mod:`roboloc.eval.align` -- time association and Umeyama alignment (SE(2), SE(3));
* :mod:`roboloc.eval.metrics` -- ATE, RPE, final error, heading error, NEES, recovery time;
* :mod:`roboloc.eval.orientation` -- rotation error and its heading / inclination split (BROAD);
* :mod:`roboloc.eval.stats` -- chi-square bounds for NEES / NIS, effective sample size;
* :mod:`roboloc.eval.evaluate` -- :func:`evaluate`, all of the above in one call;
* :mod:`roboloc.eval.readers` -- TUM, CSV, KITTI, EuRoC and ROS log topics.
"""

from __future__ import annotations

from roboloc.eval.align import (
    ALIGNMENTS,
    Alignment,
    AlignmentMode,
    align_trajectory,
    associate,
    umeyama,
)
from roboloc.eval.evaluate import Evaluation, evaluate, is_planar
from roboloc.eval.metrics import (
    AteResult,
    RpeResult,
    ate,
    final_error,
    heading_errors,
    nees,
    position_errors,
    recovery_time,
    rpe,
    signal_rmse,
)
from roboloc.eval.orientation import OrientationErrors, orientation_errors, quaternion_errors
from roboloc.eval.readers import read_trajectory
from roboloc.eval.stats import (
    ConsistencyTest,
    chi_square_mean_bounds,
    consistency_test,
    effective_sample_size,
    integrated_autocorrelation_time,
)
from roboloc.eval.trajectory import Trajectory

__all__ = [
    "ALIGNMENTS",
    "Alignment",
    "AlignmentMode",
    "AteResult",
    "ConsistencyTest",
    "Evaluation",
    "OrientationErrors",
    "RpeResult",
    "Trajectory",
    "align_trajectory",
    "associate",
    "ate",
    "chi_square_mean_bounds",
    "consistency_test",
    "effective_sample_size",
    "evaluate",
    "final_error",
    "heading_errors",
    "integrated_autocorrelation_time",
    "is_planar",
    "nees",
    "orientation_errors",
    "position_errors",
    "quaternion_errors",
    "read_trajectory",
    "recovery_time",
    "rpe",
    "signal_rmse",
    "umeyama",
]
