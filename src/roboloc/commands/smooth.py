"""``roboloc smooth CONFIG --bag LOG``: the offline runner, then an RTS backward pass (and, with
``--method batch``, the full-log optimisation)."""

from __future__ import annotations

import argparse
import sys
from typing import TYPE_CHECKING

from roboloc.errors import ConfigError

if TYPE_CHECKING:
    from roboloc.core.fusion import AnyMeasurement
    from roboloc.core.measurement import Outcome

from ._view import linger_notice, open_session, view_options
from .run import _check_arguments, _Progress, write_and_report
from .run import add_arguments as add_run_arguments

__all__ = ["METHODS", "add_arguments", "run"]

#: the choices of ``--method``: :data:`roboloc.localize.smooth.SMOOTHING_METHODS`, written out so
#: that the argument parser does not import the smoother (a test keeps the two equal)
METHODS = ("rts", "batch")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_run_arguments(parser)
    parser.description = (
        "Run the filter described by CONFIG over a log, then smooth it backward over the whole "
        "log (Rauch-Tung-Striebel, or the full-log optimisation from it): same config, sensors, "
        "outputs and summary as 'roboloc run'."
    )
    parser.add_argument(
        "--method",
        choices=METHODS,
        default="rts",
        help=(
            "the smoother (rts: the filter's own forward pass and an RTS backward pass; batch: "
            "the maximum-a-posteriori trajectory over all fused measurements, from the RTS one)"
        ),
    )


def run(args: argparse.Namespace) -> int:
    from roboloc.config import load_filter_config
    from roboloc.config.navsat import is_chain_file
    from roboloc.localize.smooth import smooth_log

    if args.node is None and is_chain_file(args.config):
        raise ConfigError(
            f"{args.config} holds several filters and a navsat transform; roboloc smooth runs one "
            "filter. Pick it with --node NAME."
        )
    config = load_filter_config(args.config, node=args.node)
    static = _check_arguments(args)
    progress = None if args.quiet else _Progress(sys.stderr)
    options = view_options(args)
    if options is not None and args.foxglove_schemas:
        raise ConfigError(
            "The '--foxglove-schemas' parameter is for roboloc run; roboloc smooth writes the "
            "view with --view-mcap FILE. Got --foxglove-schemas."
        )
    outcomes: list[tuple[AnyMeasurement, Outcome]] = []
    result = smooth_log(
        config,
        args.bag,
        method=args.method,
        static_transforms=static,
        progress=progress,
        on_outcome=None if options is None else lambda m, o: outcomes.append((m, o)),
    )
    info = result.extra.get("smoothing")
    note = ""
    if isinstance(info, dict):
        note = (
            f"smoothed ({info['method']}): {info['steps']} steps in {info['segments']} "
            f"segment(s), backward pass {info['backward_s']:.2f} s"
        )
        if "iterations" in info:
            note += (
                f", {info['iterations']} iterations, cost {info['initial_cost']:.6g} -> "
                f"{info['final_cost']:.6g}"
            )
    if options is None:
        return write_and_report(args, config, result, note=note)
    # the smoothed estimates exist only now: the view plays them (paced with --rate) with the
    # forward pass's measurements, then the summary is printed and the server lingers
    topics = [s.topic for s in config.sensors]
    with open_session(
        options, config, log=args.bag, topics=topics, static_transforms=static
    ) as view:
        view.replay(result.estimates, outcomes)
        view.finish()
        code = write_and_report(args, config, result, note=note)
        linger_notice(view)
        view.linger()
    return code
