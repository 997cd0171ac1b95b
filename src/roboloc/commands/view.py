"""``roboloc view LOG [--estimate E] [--reference R]``: a recorded log, and trajectories beside
it, served to Foxglove (docs/view.md)."""

from __future__ import annotations

import argparse
import sys

from roboloc.errors import ConfigError

from ._view import add_view_arguments, announce, linger_notice, view_options

__all__ = ["DEFAULT_PORT", "add_arguments", "run"]

#: Foxglove's usual WebSocket port, served when neither --foxglove nor --view-mcap is given.
DEFAULT_PORT = "8765"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.description = (
        "Serve a recorded log (any input format) over Foxglove's WebSocket protocol, with an "
        "estimate and a reference trajectory beside it if given: its odometry and poses as "
        "paths, its GPS fixes on the map, its transforms."
    )
    parser.add_argument("log", help="the log: .bag, ROS 2 bag folder/.db3, .mcap")
    parser.add_argument("--estimate", help="a trajectory: TUM, CSV, KITTI, EuRoC or a log")
    parser.add_argument("--estimate-topic", help="the estimate's topic when it is a log")
    parser.add_argument("--reference", help="a reference trajectory (same formats)")
    parser.add_argument("--reference-topic", help="the reference's topic when it is a log")
    parser.add_argument(
        "--frame", default="odom", help="the frame the trajectories are drawn in (default odom)"
    )
    add_view_arguments(parser)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from roboloc.eval import read_trajectory
    from roboloc.view import ViewFrames, ViewSession
    from roboloc.view.playback import TrackArrays, play_log

    if args.foxglove_schemas:
        raise ConfigError(
            "The '--foxglove-schemas' parameter is for roboloc run; roboloc view writes an MCAP "
            "file with --view-mcap FILE. Got --foxglove-schemas."
        )
    if args.foxglove is None and args.view_mcap is None:
        args.foxglove = DEFAULT_PORT
    options = view_options(args)
    if options is None:  # pragma: no cover - a port is always set above
        return 0
    tracks: dict[str, TrackArrays] = {}
    for name, path, topic in (
        ("estimate", args.estimate, args.estimate_topic),
        ("reference", args.reference, args.reference_topic),
    ):
        if path is None:
            continue
        trajectory = read_trajectory(path, topic=topic)
        tracks[name] = TrackArrays(
            stamps=np.asarray(trajectory.stamps, dtype=np.float64),
            positions=np.asarray(trajectory.positions, dtype=np.float64),
            q_xyzw=np.asarray(trajectory.q_xyzw, dtype=np.float64),
            frame_id=args.frame,
        )
    frames = ViewFrames(world_frame=args.frame, base_link_frame="base_link", state_names=())
    with ViewSession(frames, options) as session:
        announce(session)
        counts = play_log(session, args.log, tracks=tracks, rate=options.rate)
        session.finish()
        shown = sum(counts.shown.values())
        skipped = ", ".join(f"{t}: {n}" for t, n in sorted(counts.skipped.items()))
        poses = ", ".join(f"{name}: {n} poses" for name, n in counts.poses.items())
        print(
            f"played {shown} messages of {args.log}"
            + (f" ({poses})" if poses else "")
            + (f"; not shown (no view of their type): {skipped}" if skipped else ""),
            file=sys.stderr,
        )
        linger_notice(session)
        session.linger()
    return 0
