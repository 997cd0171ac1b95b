"""``roboloc eval --estimate EST --reference REF``: compare a trajectory with ground truth."""

from __future__ import annotations

import argparse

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


def run(args: argparse.Namespace) -> int:
    import dataclasses
    import json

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
    result = evaluate(
        estimate, reference, align=args.align, max_dt=args.max_dt, offset_s=args.offset
    ).to_dict()
    if args.json:
        print(json.dumps(result, indent=2, allow_nan=False))
    else:
        print(evaluation_table(result))
    return 0
