"""The Foxglove options of ``roboloc run``, ``smooth``, ``view`` and ``ros1`` (docs/view.md)."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Iterable
from pathlib import Path
from typing import TYPE_CHECKING

from roboloc.errors import ConfigError

if TYPE_CHECKING:
    from roboloc.config import FilterConfig
    from roboloc.frames import Transform
    from roboloc.view import ViewOptions, ViewSession
    from roboloc.view.worker import ViewProcess

__all__ = ["add_view_arguments", "announce", "linger_notice", "open_session", "view_options"]


def add_view_arguments(parser: argparse.ArgumentParser, *, replay: bool = True) -> None:
    """The server options; with ``replay`` also the pacing and the MCAP ones."""
    group = parser.add_argument_group("Foxglove view (pip install 'roboloc[view]')")
    group.add_argument(
        "--foxglove",
        metavar="[HOST:]PORT",
        help="serve the run live over Foxglove's WebSocket protocol (host default 127.0.0.1)",
    )
    group.add_argument(
        "--foxglove-linger",
        type=float,
        metavar="SECONDS",
        help="keep the server up this long after the run (default: until Ctrl-C)",
    )
    group.add_argument(
        "--foxglove-wait",
        type=float,
        default=0.0,
        metavar="SECONDS",
        help="wait up to SECONDS for a viewer to subscribe before starting (default 0)",
    )
    if not replay:
        return
    group.add_argument(
        "--rate",
        type=float,
        metavar="R",
        help="pace the replay at R x real time (default: as fast as possible)",
    )
    group.add_argument(
        "--foxglove-schemas",
        action="store_true",
        help="write --output (.mcap) with Foxglove schemas instead of ROS messages",
    )
    group.add_argument(
        "--view-mcap",
        metavar="FILE",
        help="also write the view's channels (Foxglove schemas) into this MCAP file",
    )


def view_options(args: argparse.Namespace) -> ViewOptions | None:
    """The view the arguments ask for (None: no view, nothing imported).

    Raises:
        ConfigError: an option without what it needs, or a bad address or rate.
    """
    address_text = getattr(args, "foxglove", None)
    schemas = getattr(args, "foxglove_schemas", False)
    mcap = getattr(args, "view_mcap", None)
    if schemas:
        output = getattr(args, "output", None)
        if not output or Path(output).suffix != ".mcap":
            raise ConfigError(
                "The '--foxglove-schemas' parameter must come with an --output ending in .mcap. "
                f"Got --output {output!r}."
            )
        if mcap:
            raise ConfigError(
                "The '--view-mcap' parameter must not be given with --foxglove-schemas (which "
                f"writes the view into --output). Got --view-mcap {mcap!r}."
            )
        mcap = output
    if address_text is None and mcap is None:
        if getattr(args, "rate", None) is not None:
            raise ConfigError(
                "The '--rate' parameter paces a view and must come with --foxglove. Got --rate "
                f"{args.rate} alone."
            )
        return None
    from roboloc.view import ViewOptions, parse_address

    mcap_path = None
    if mcap is not None:
        mcap_path = Path(mcap)
        if not mcap_path.resolve().parent.is_dir():
            raise ConfigError(
                f"The folder of the MCAP file must exist. Got {mcap_path.resolve().parent}."
            )
    return ViewOptions(
        address=None if address_text is None else parse_address(address_text),
        mcap_path=mcap_path,
        rate=getattr(args, "rate", None),
        wait_s=args.foxglove_wait,
        linger_s=args.foxglove_linger,
    )


def open_session(
    options: ViewOptions,
    config: FilterConfig,
    *,
    log: str | None,
    topics: Iterable[str] = (),
    static_transforms: Iterable[tuple[str, str, Transform]] = (),
    worker: bool = False,
) -> ViewSession | ViewProcess:
    """A started view of a run of ``config`` (server up, MCAP file open), announced; with
    ``worker``, in a process of its own (:class:`~roboloc.view.worker.ViewProcess`)."""
    from roboloc.view import ViewFrames, ViewSession
    from roboloc.view.worker import ViewProcess

    frames = ViewFrames(
        world_frame=config.world_frame.lstrip("/"),
        base_link_frame=config.base_link_frame_output.lstrip("/"),
        state_names=tuple(config.layout.names),
    )
    statics = [(s.parent, s.child, s.transform) for s in config.static_transforms]
    session = (ViewProcess if worker else ViewSession)(
        frames,
        options,
        topics=topics,
        fixes=log,
        static_transforms=[*statics, *static_transforms],
    )
    announce(session)
    return session


def announce(session: ViewSession | ViewProcess) -> None:
    """Say where the server listens (on stderr), then wait for a viewer if asked."""
    url = session.url
    if url is None:
        return
    print(
        f"roboloc: Foxglove server at {url} (Foxglove: Open connection -> Foxglove WebSocket)",
        file=sys.stderr,
        flush=True,
    )
    if session.options.wait_s > 0 and not session.wait_for_client():
        print(
            f"roboloc: no viewer subscribed within {session.options.wait_s:g} s; starting",
            file=sys.stderr,
            flush=True,
        )


def linger_notice(session: ViewSession | ViewProcess) -> None:
    """Tell how long the server stays up after the run."""
    if session.url is None:
        return
    linger = session.options.linger_s
    how = "until Ctrl-C" if linger is None else f"for {linger:g} s"
    print(f"roboloc: the run is done; serving {session.url} {how}", file=sys.stderr, flush=True)
