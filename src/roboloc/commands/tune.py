"""``roboloc tune CONFIG --bag LOG... --params SPEC --trials N --output TUNED.yaml``."""

from __future__ import annotations

import argparse

from roboloc.commands.batch import add_engine_arguments

__all__ = ["add_arguments", "run"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.description = (
        "Search noise parameters of CONFIG over logs with optuna (TPE, seeded), the trials "
        "evaluated in parallel on Dask; write the tuned YAML (only the tuned values changed) "
        "and a report (docs/fleet.md)."
    )
    parser.add_argument("config", help="robot_localization parameters (ROS 2 / ROS 1 YAML)")
    parser.add_argument("--bag", nargs="+", required=True, metavar="LOG", help="the logs")
    parser.add_argument(
        "--reference",
        nargs="+",
        metavar="REF",
        help="one reference per log (TUM, CSV, or a log with --reference-topic); without: the "
        "innovations' objective (NIS consistency plus one-step prediction error)",
    )
    parser.add_argument(
        "--reference-topic",
        default="/ground_truth/odom",
        help="topic read from a reference that is a log (default /ground_truth/odom)",
    )
    parser.add_argument(
        "--params",
        required=True,
        action="append",
        metavar="SPEC",
        help="NAME[=LOW:HIGH],...: process_noise_covariance.<variable>, "
        "<sensor>_<rejection threshold key>, <sensor>_covariance_scale (log-scale ranges; "
        "repeatable)",
    )
    parser.add_argument("--trials", type=int, required=True, help="optuna trials")
    parser.add_argument("--output", "-o", required=True, help="the tuned configuration (YAML)")
    parser.add_argument("--seed", type=int, default=0, help="the sampler's seed (default 0)")
    parser.add_argument(
        "--holdout", type=int, default=0, help="keep the last K logs out of the search"
    )
    parser.add_argument("--node", help="which node of a multi-node parameter file to tune")
    add_engine_arguments(parser)
    parser.add_argument("--quiet", "-q", action="store_true", help="no progress bar or report")


def run(args: argparse.Namespace) -> int:
    from roboloc.fleet import tune

    result = tune(
        args.config,
        args.bag,
        params=args.params,
        trials=args.trials,
        output=args.output,
        references=args.reference,
        reference_topic=args.reference_topic,
        holdout=args.holdout,
        seed=args.seed,
        workers=args.workers,
        scheduler=args.scheduler,
        node=args.node,
        progress=not args.quiet,
    )
    if not args.quiet:
        print(f"objective: {result.objective_kind}; {len(result.objectives)} trials")
        start = result.start_objective
        print(
            f"best {result.best_objective:.4g}"
            + ("" if start is None else f" (original {start:.4g})")
        )
        for name, value in result.best_values.items():
            print(f"  {name}: {value:.6g}")
        if result.importances:
            print(
                "importances: " + ", ".join(f"{k} {v:.2f}" for k, v in result.importances.items())
            )
        if result.holdout_logs:
            print(
                f"held out ({len(result.holdout_logs)} logs): original "
                f"{result.holdout_original:.4g}, tuned {result.holdout_tuned:.4g}"
            )
        print(f"wrote {result.output} and {result.report}, {result.wall_s:.1f} s")
    return 0
