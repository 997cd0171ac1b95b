"""``roboloc run CONFIG --bag LOG``: the offline runner."""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence
from contextlib import nullcontext
from pathlib import Path
from typing import TYPE_CHECKING, TextIO

from roboloc.errors import ConfigError, DataError, FrameError

if TYPE_CHECKING:
    from roboloc.config import FilterConfig
    from roboloc.core.state import Gaussian
    from roboloc.io import EstimateWriter
    from roboloc.localize.runner import RunResult, StaticTf

# numpy, numba and the log readers are imported by the functions that run a command, not here:
# ``roboloc --help`` and a bad argument import none of them

from ._view import add_view_arguments, linger_notice, open_session, view_options

if TYPE_CHECKING:
    from roboloc.view import ViewOptions

__all__ = ["add_arguments", "format_summary", "report", "run", "write_and_report"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.description = "Run the filter described by CONFIG over the sensor topics of a log."
    parser.add_argument(
        "config", help="robot_localization parameters: ROS 2 YAML, ROS 1 YAML or launch XML"
    )
    parser.add_argument("--bag", required=True, help="the log: .bag, ROS 2 bag folder/.db3, .mcap")
    parser.add_argument("--output", "-o", help="estimates: .tum, .csv, .bag or .mcap (by suffix)")
    parser.add_argument("--node", help="which node of a multi-node parameter file to run")
    parser.add_argument(
        "--static-tf",
        action="append",
        default=[],
        metavar='"x y z yaw pitch roll parent child"',
        help="a static transform, in static_transform_publisher's argument order (repeatable)",
    )
    parser.add_argument("--quiet", "-q", action="store_true", help="no progress bar or summary")
    add_view_arguments(parser)


class _Progress:
    """A one-line progress bar on a terminal; silent when not a terminal."""

    def __init__(self, stream: TextIO) -> None:
        self.stream = stream
        self.enabled = stream.isatty()

    def __call__(self, done: int, total: int) -> None:
        if not self.enabled or total <= 0:
            return
        width = 30
        filled = int(width * min(done, total) / total)
        self.stream.write(f"\r[{'#' * filled}{'.' * (width - filled)}] {done}/{total} messages")
        if done >= total:
            self.stream.write("\n")
        self.stream.flush()


def format_summary(result: RunResult) -> str:
    """The end-of-run table: per topic read / fused / rejected / dropped, then totals.

    The final state follows, named by its layout: the pose, the angular accelerations when the
    state holds them, and the bias states by name with their standard deviations.
    """
    from roboloc.core.layout import OMNI_3D
    from roboloc.frames import estimate_pose
    from roboloc.io import SalvageReport

    rows = [("topic", "read", "fused", "rejected", "dropped", "why dropped")]
    for topic, st in sorted(result.topics.items()):
        why = ", ".join(f"{reason}: {n}" for reason, n in st.dropped.most_common())
        rows.append((topic, str(st.read), str(st.fused), str(st.rejected),
                     str(st.dropped_total), why or "-"))  # fmt: skip
    widths = [max(len(r[i]) for r in rows) for i in range(5)]
    lines = [
        "  ".join(r[i].ljust(widths[i]) if i == 0 else r[i].rjust(widths[i]) for i in range(5))
        + "  "
        + r[5]
        for r in rows
    ]
    lines.append(
        f"data {result.data_duration_s:.1f} s, wall {result.wall_s:.2f} s, "
        f"real-time factor {result.realtime_factor:.0f}x, "
        f"{result.fusion.processed} measurements processed, "
        f"{result.fusion.lagged_dropped} lagged dropped, {result.fusion.replays} replays"
        + (
            f", {result.fusion.late_corrected} late corrected without prediction"
            if result.fusion.late_corrected
            else ""
        )
    )
    reanchors = result.extra.get("stamp_reanchors")
    if isinstance(reanchors, list):
        for r in reanchors:
            lines.append(
                f"stamps re-anchored: {r.topic} at {r.stamp_s:.3f} s, its clock jumped by "
                f"{r.jump_s:+.3f} s"
            )
    if result.extra.get("ticks_skipped"):
        lines.append(f"timer ticks skipped (clock leaps): {result.extra['ticks_skipped']}")
    events = [
        f"{topic}: " + ", ".join(f"{kind} {n}" for kind, n in st.events.most_common())
        for topic, st in sorted(result.topics.items())
        if st.events
    ]
    if events:
        lines.append("protections: " + "; ".join(events))
    adaptive = _adaptive_line(result.extra)
    if adaptive:
        lines.append(adaptive)
    salvage = result.extra.get("salvage")
    if isinstance(salvage, SalvageReport):
        lines.append(f"damaged log: {salvage.describe()}")
    if result.extra.get("read_error"):
        lines.append(f"reading stopped early: {result.extra['read_error']}")
    final = result.final
    if final is not None:
        pose = estimate_pose(final)
        (px, py, pz), (roll, pitch, yaw) = pose.position, pose.rpy
        lines.append(
            f"final t={final.stamp:.3f} s  x={px:.4f} y={py:.4f} z={pz:.4f}  "
            f"roll={roll:.4f} pitch={pitch:.4f} yaw={yaw:.4f}"
        )
        layout = final.layout
        if layout.motion != OMNI_3D.motion:
            lines.append(f"state: {' '.join(layout.motion)}")
        x, P = final.x, final.P

        def named(indices: Sequence[int]) -> str:
            names = layout.names
            return ", ".join(
                f"{names[i]}={x[i]:.4f} (std {math.sqrt(max(P[i, i], 0.0)):.4f})" for i in indices
            )

        angular = layout.block("angular_acceleration")
        if angular.size:
            lines.append("angular acceleration: " + named([int(i) for i in angular]))
        if layout.biases and x.shape[0] == layout.size:
            lines.append("estimated biases: " + named([int(i) for i in layout.bias_indices]))
    return "\n".join(lines)


def _adaptive_line(extra: dict[str, object]) -> str:
    """The adaptive noise scales at the end of the run, per topic (empty: none configured)."""
    parts = []
    scales = extra.get("noise_scales")
    if isinstance(scales, dict):
        for source, (topic, value) in sorted(scales.items(), key=lambda item: item[1]):
            parts.append(f"{topic}: {source} x{value:.3g}")
    process = extra.get("process_noise_scale")
    if isinstance(process, float):
        parts.append(f"process noise x{process:.3g}")
    return "adaptive noise scales: " + "; ".join(parts) if parts else ""


def _run_chain(args: argparse.Namespace, static: list[StaticTf]) -> int:
    """A file with filters and a navsat transform (the peer's dual-EKF GPS setup)."""
    from roboloc.config import load_chain_config
    from roboloc.io import write_estimates
    from roboloc.localize.chain import format_navsat_summary, run_chain

    chain = load_chain_config(args.config)
    progress = None if args.quiet else _Progress(sys.stderr)
    result = run_chain(chain, args.bag, static_transforms=static, progress=progress)
    main = result.filters[result.output_filter]
    if main.final is None:
        raise DataError(
            f"No measurement of {args.bag} could be fused by {result.output_filter}, so there is "
            "no estimate (see the warnings above)."
        )
    config = chain.filter(result.output_filter)
    if args.output:
        write_estimates(
            args.output,
            main.estimates,
            world_frame=config.world_frame,
            base_link_frame=config.base_link_frame_output,
        )
    if not args.quiet:
        for name, node_result in result.filters.items():
            print(f"== {name}")
            print(format_summary(node_result))
        print(format_navsat_summary(result))
        if args.output:
            print(
                f"wrote {len(main.estimates)} estimates of {result.output_filter} to {args.output}"
            )
    return 0 if all(math.isfinite(v) for v in main.final.x) else 1


def _check_arguments(args: argparse.Namespace) -> list[StaticTf]:
    """The --static-tf transforms; and the output folder must exist before hours of work."""
    from roboloc.frames import parse_static_transform_args

    try:
        static = [parse_static_transform_args(text) for text in args.static_tf]
    except FrameError as err:
        raise ConfigError(f"--static-tf: {err}") from err
    if args.output:
        out_dir = Path(args.output).resolve().parent
        if not out_dir.is_dir():
            raise DataError(f"The output folder {out_dir} does not exist.")
    return static


def _output(args: argparse.Namespace, config: FilterConfig) -> EstimateWriter:
    """The ``--output`` file, written as the estimates come."""
    from roboloc.io import EstimateWriter

    return EstimateWriter(
        args.output, world_frame=config.world_frame, base_link_frame=config.base_link_frame_output
    )


def run(args: argparse.Namespace) -> int:
    from roboloc.config import load_filter_config
    from roboloc.config.navsat import is_chain_file
    from roboloc.localize import runner

    if args.node is None and is_chain_file(args.config):
        if view_options(args) is not None:
            raise ConfigError(
                f"The Foxglove view shows one filter; {args.config} holds several filters and a "
                "navsat transform. Pick one with --node NAME."
            )
        return _run_chain(args, _check_arguments(args))
    config = load_filter_config(args.config, node=args.node)
    static = _check_arguments(args)
    options = view_options(args)
    if options is not None:
        return _run_with_view(args, config, static, options)
    progress = None if args.quiet else _Progress(sys.stderr)
    # the estimates stream into --output as they are made (none is kept in memory); the file
    # appears only when the run succeeds
    with _output(args, config) if args.output else nullcontext() as out:
        result = runner.run_log(
            config,
            args.bag,
            static_transforms=static,
            progress=progress,
            sink=None if out is None else out.add,
        )
        _check_final(args, result)
    return report(args, result)


def _check_final(args: argparse.Namespace, result: RunResult) -> None:
    if result.final is None:
        raise DataError(
            f"No measurement of {args.bag} could be fused, so there is no estimate "
            "(see the warnings above)."
        )


def _run_with_view(
    args: argparse.Namespace, config: FilterConfig, static: list[StaticTf], options: ViewOptions
) -> int:
    """The run with a Foxglove view: each estimate goes to --output (unless the view writes
    it, --foxglove-schemas) and to the view, each measurement's outcome to the view."""
    from roboloc.localize.runner import run_log

    progress = None if args.quiet or options.rate is not None else _Progress(sys.stderr)
    ros_output = args.output and not args.foxglove_schemas
    topics = [s.topic for s in config.sensors]
    with (
        (
            open_session(
                options,
                config,
                log=args.bag,
                topics=topics,
                static_transforms=static,
                worker=True,
            )
        ) as view,
        _output(args, config) if ros_output else nullcontext() as out,
    ):
        sink = view.estimate
        if out is not None:
            add, show = out.add, view.estimate

            def sink(estimate: Gaussian) -> None:
                add(estimate)
                show(estimate)

        result = run_log(
            config,
            args.bag,
            static_transforms=static,
            progress=progress,
            on_outcome=view.outcome,
            sink=sink,
        )
        _check_final(args, result)
        view.finish()
        code = report(args, result)
        linger_notice(view)
        view.linger()
    return code


def write_and_report(
    args: argparse.Namespace, config: FilterConfig, result: RunResult, *, note: str = ""
) -> int:
    """Write the estimates of ``result`` to ``--output``, then :func:`report`."""
    if args.output:
        with _output(args, config) as out:
            for estimate in result.estimates:
                out.add(estimate)
    return report(args, result, note=note)


def report(args: argparse.Namespace, result: RunResult, *, note: str = "") -> int:
    """Print the summary (and ``note``, and what went to ``--output``) unless ``--quiet``; the
    exit code: 0, or 1 when the final state is not finite."""
    if not args.quiet:
        print(format_summary(result))
        if note:
            print(note)
        if args.output:
            print(f"wrote {result.estimate_count} estimates to {args.output}")
    final = result.final
    return 0 if final is not None and all(math.isfinite(v) for v in final.x) else 1
