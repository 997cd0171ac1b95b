"""``roboloc eval --estimate EST --reference REF``: compare a trajectory with ground truth."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from roboloc.eval import Evaluation, Trajectory

__all__ = ["add_arguments", "run"]

_FORMATS = ("auto", "tum", "csv", "euroc", "kitti", "log")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.description = (
        "Evaluate an estimated trajectory against a reference: ATE (with or without alignment), "
        "RPE, final error, heading error and, when the estimate has a covariance, NEES."
    )
    parser.add_argument("--estimate", "-e", required=True, help="estimate: TUM, CSV, KITTI, log")
    parser.add_argument("--reference", "-r", required=True, help="reference (ground truth)")
    parser.add_argument(
        "--align",
        choices=("none", "se2", "se3"),
        default="none",
        help="rigid alignment of the estimate onto the reference (default none)",
    )
    parser.add_argument(
        "--max-dt",
        type=float,
        default=0.01,
        help="largest time difference of an associated pair, s (default 0.01)",
    )
    parser.add_argument(
        "--offset",
        type=float,
        default=0.0,
        help="seconds added to the estimate's stamps before association",
    )
    parser.add_argument("--estimate-topic", help="topic of the estimate in a log")
    parser.add_argument("--reference-topic", help="topic of the reference in a log")
    parser.add_argument("--estimate-format", choices=_FORMATS, default="auto")
    parser.add_argument("--reference-format", choices=_FORMATS, default="auto")
    parser.add_argument(
        "--frames",
        nargs=2,
        metavar=("PARENT", "CHILD"),
        help="the transform to read from a /tf topic (both trajectories)",
    )
    parser.add_argument("--kitti-times", help="times file for a KITTI reference")
    parser.add_argument(
        "--positions-only",
        action="store_true",
        help="the reference has no orientation (RPE from displacements, no heading error); "
        "implied by a TUM reference that the dataset loaders mark so",
    )
    parser.add_argument("--json", action="store_true", help="print the results as JSON")
    parser.add_argument(
        "--plots",
        metavar="DIR",
        help="also write trajectory.png, errors.png and nees.png (estimate against reference) "
        "into DIR",
    )


def run(args: argparse.Namespace) -> int:
    import dataclasses
    import json
    import sys

    from roboloc.eval import evaluate, read_trajectory
    from roboloc.report.table import evaluation_table

    parent, child = args.frames if args.frames else (None, None)
    estimate = read_trajectory(
        args.estimate, fmt=args.estimate_format, topic=args.estimate_topic,
        parent_frame=parent, child_frame=child,
    )  # fmt: skip
    reference = read_trajectory(
        args.reference, fmt=args.reference_format, topic=args.reference_topic,
        parent_frame=parent, child_frame=child, kitti_times=args.kitti_times,
    )  # fmt: skip
    if args.positions_only:
        reference = dataclasses.replace(reference, orientation=False)
    evaluation = evaluate(
        estimate, reference, align=args.align, max_dt=args.max_dt, offset_s=args.offset
    )
    result = evaluation.to_dict()
    written = _plots(Path(args.plots), evaluation, reference) if args.plots else []
    if args.json:
        print(json.dumps(result, indent=2, allow_nan=False), flush=True)
    else:
        print(evaluation_table(result), flush=True)
    if written:
        print(f"wrote {', '.join(str(p) for p in written)}", file=sys.stderr)
    return 0


def _plots(folder: Path, evaluation: Evaluation, reference: Trajectory) -> list[Path]:
    """The evaluation's plots in ``folder`` (created if needed); matplotlib loads only here."""
    from roboloc.errors import DataError
    from roboloc.report.plots import plot_errors, plot_nees, plot_trajectories

    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise DataError(f"Cannot create the plot folder {folder}: {err}") from err
    est = evaluation.aligned
    names = f"{Path(est.name).name} against {Path(reference.name).name}"
    t0 = float(reference.stamps[0])
    paths = [folder / "trajectory.png", folder / "errors.png", folder / "nees.png"]
    plot_trajectories(
        paths[0], title=names, truth=reference, estimate=est, estimate_label="estimate"
    )
    plot_errors(paths[1], evaluation, title=f"errors: {names}", t0=t0)
    plot_nees(paths[2], evaluation, title=f"position NEES: {names}", t0=t0)
    return paths
