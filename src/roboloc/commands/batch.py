"""``roboloc batch CONFIG LOG... --out DIR``: one configuration over many logs on Dask."""

from __future__ import annotations

import argparse
import sys

__all__ = ["add_arguments", "add_engine_arguments", "run"]


def add_engine_arguments(parser: argparse.ArgumentParser) -> None:
    """``--workers N`` or ``--scheduler ADDRESS`` (shared with ``roboloc tune``)."""
    engine = parser.add_mutually_exclusive_group()
    engine.add_argument(
        "--workers", type=int, help="worker processes of the local Dask cluster (default 2)"
    )
    engine.add_argument(
        "--scheduler", metavar="ADDRESS", help="a running Dask scheduler, e.g. tcp://host:8786"
    )


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.description = (
        "Run the filter of CONFIG over many logs, one Dask task per log (what `roboloc run` "
        "does for each), and write each log's estimate and one summary (CSV, JSON, HTML) with "
        "ATE, final error and NEES where a reference exists and the per-topic counts."
    )
    parser.add_argument("config", help="robot_localization parameters: ROS 2 / ROS 1 YAML, XML")
    parser.add_argument("logs", nargs="+", metavar="LOG", help="the logs (.bag, .mcap, .db3)")
    parser.add_argument("--out", required=True, help="output folder (created)")
    refs = parser.add_mutually_exclusive_group()
    refs.add_argument(
        "--reference-dir", metavar="DIR", help="references named as the logs (NAME.tum, ...)"
    )
    refs.add_argument(
        "--references", metavar="GLOB", help="reference files; matched to logs by name"
    )
    parser.add_argument(
        "--reference-topic",
        default="/ground_truth/odom",
        help="topic read from a reference that is a log (default /ground_truth/odom)",
    )
    add_engine_arguments(parser)
    parser.add_argument("--smooth", choices=("rts",), help="smooth each log (roboloc smooth)")
    parser.add_argument("--node", help="which node of a multi-node parameter file to run")
    parser.add_argument("--no-plots", action="store_true", help="no plot per log")
    parser.add_argument("--quiet", "-q", action="store_true", help="no progress bar or table")


def run(args: argparse.Namespace) -> int:
    from roboloc.fleet import batch

    result = batch(
        args.config,
        args.logs,
        out_dir=args.out,
        reference_dir=args.reference_dir,
        references=args.references,
        reference_topic=args.reference_topic,
        workers=args.workers,
        scheduler=args.scheduler,
        smooth=args.smooth,
        node=args.node,
        progress=not args.quiet,
        plots=not args.no_plots,
    )
    if not args.quiet:
        for row in result.rows:
            ate = "-" if row.ate_rmse_m is None else f"{row.ate_rmse_m:.3f} m"
            status = "ok" if row.ok else f"FAILED ({row.error})"
            print(f"{row.name}: ATE {ate}, {row.estimates} estimates, {status}")
        print(
            f"{len(result.rows)} logs, {len(result.failed)} failed, {result.wall_s:.1f} s; "
            f"wrote {result.summary_csv}, {result.summary_json}, {result.summary_html}"
        )
    for row in result.failed:
        print(f"roboloc batch: {row.name}: {row.error}", file=sys.stderr)
    return 3 if result.failed else 0
