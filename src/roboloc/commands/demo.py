"""``roboloc demo [--scenario NAME|all] [--out DIR]``: simulate, fuse, evaluate and report."""

from __future__ import annotations

import argparse
import sys

__all__ = ["add_arguments", "run"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.description = (
        "Simulate each scenario, fuse it with its shipped configuration (examples/sim/), "
        "evaluate against the ground truth, and write DIR/summary.json, DIR/report.html and "
        "plots."
    )
    parser.add_argument("--scenario", "-s", default="all", help="a scenario name, or all")
    parser.add_argument("--out", "-o", default="out/demo", help="output folder (out/demo)")
    parser.add_argument("--seed", type=int, default=1, help="random seed (default 1)")
    parser.add_argument("--config-dir", help="folder of the scenario configs (examples/sim)")
    parser.add_argument("--no-plots", action="store_true", help="skip the PNGs and HTML")
    parser.add_argument(
        "--no-smoothing",
        action="store_true",
        help="skip the smoothed rows (roboloc smooth --method rts and batch on each log)",
    )
    parser.add_argument(
        "--no-adaptive",
        action="store_true",
        help="skip the adaptive-noise columns (each log fused again with adaptive noise)",
    )
    parser.add_argument("--quiet", "-q", action="store_true", help="print nothing")


def run(args: argparse.Namespace) -> int:
    import time
    from pathlib import Path

    from roboloc.report.demo import run_demo
    from roboloc.report.table import adaptive_table, demo_table, smoothing_table
    from roboloc.sim import SCENARIOS

    names = list(SCENARIOS) if args.scenario == "all" else [args.scenario]
    started = time.perf_counter()

    def progress(name: str) -> None:
        if not args.quiet:
            print(f"scenario {name} ...", file=sys.stderr, flush=True)

    reports = run_demo(
        names,
        args.out,
        seed=args.seed,
        config_dir=args.config_dir,
        plots=not args.no_plots,
        progress=progress,
        smoothing=not args.no_smoothing,
        adaptive=not args.no_adaptive,
    )
    if not args.quiet:
        summaries = [r.to_dict() for r in reports]
        print(demo_table(summaries))
        smoothed = smoothing_table(summaries)
        if smoothed:
            print()
            print(smoothed)
        adaptive = adaptive_table(summaries)
        if adaptive:
            print()
            print(adaptive)
        out = Path(args.out)
        written = [out / "summary.json"] + ([] if args.no_plots else [out / "report.html"])
        print(
            f"wrote {', '.join(map(str, written))} and one folder per scenario "
            f"in {time.perf_counter() - started:.1f} s"
        )
    return 0
