"""What the Foxglove view costs a run: ``run_log`` on the peer's test1.bag without a view, with
the server and no client, with a client subscribed to every channel (in a process of its own,
as Foxglove would be), and writing the view's MCAP file.

Usage: python benchmarks/bench_view.py [--bag PATH] [--config PATH] [--in-process]

The view runs as ``roboloc run`` runs it: in a process of its own (ViewProcess), the run
handing it each estimate and outcome; ``--in-process`` times the view in the run's own process
(ViewSession, what the other commands use).  The time of a row runs from the start of the
replay to the end of ``finish()`` (the view has published everything and closed its MCAP file).
One run per row after a warm-up run (the machine is shared: no loops); the overhead is against
the run without a view, in wall time and in CPU time of this process (all its threads, the
run's); then the CPU time of the view's process and of the client's (the two share the
machine's cores with the run).  The issue's target: at most 20 % with a client connected.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "robot_localization"
if not DATA.is_dir():
    DATA = Path("/work/shared/data/robot_localization")
CONFIG = DATA / "config" / "noetic_test_ekf_localization_node_bag1.test"


def _client(url: str, skip: str = "") -> int:
    """Subscribe to every channel of ``url`` (but those whose topic starts with ``skip``, when
    given) and read until the server goes away."""
    from websockets.exceptions import ConnectionClosed
    from websockets.sync.client import connect
    from websockets.typing import Subprotocol

    protocols = [Subprotocol("foxglove.websocket.v1"), Subprotocol("foxglove.sdk.v1")]
    deadline = time.monotonic() + 60.0
    while True:
        try:
            opening = connect(url, subprotocols=protocols, max_size=None)
            ws = opening.__enter__()
            break
        except OSError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.1)
    frames = 0
    next_id = 1
    try:
        while True:
            frame = ws.recv()
            if isinstance(frame, str):
                op = json.loads(frame)
                if op.get("op") == "advertise":
                    subs = []
                    for channel in op["channels"]:
                        if skip and channel["topic"].startswith(skip):
                            continue
                        subs.append({"id": next_id, "channelId": channel["id"]})
                        next_id += 1
                    ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
            else:
                frames += 1
    except ConnectionClosed:
        pass
    print(frames)
    return 0


def _timed(run: Callable[[], object]) -> tuple[float, float, float, float]:
    """Wall and CPU seconds (CPU: every thread of this process, the server's too; no view
    process, no client)."""
    started, cpu = time.perf_counter(), time.process_time()
    run()
    return time.perf_counter() - started, time.process_time() - cpu, 0.0, 0.0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--bag", default=str(DATA / "test1.bag"))
    parser.add_argument("--config", default=str(CONFIG))
    parser.add_argument(
        "--in-process", action="store_true", help="the view in the run's own process"
    )
    parser.add_argument("--client", help=argparse.SUPPRESS)
    parser.add_argument("--skip", default="", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.client:
        return _client(args.client, args.skip)

    from roboloc.config import load_filter_config
    from roboloc.localize.runner import run_log
    from roboloc.view import ServerAddress, ViewFrames, ViewOptions, ViewSession
    from roboloc.view.worker import ViewProcess

    config = load_filter_config(args.config)
    frames = ViewFrames(
        world_frame=config.world_frame,
        base_link_frame=config.base_link_frame_output,
        state_names=tuple(config.layout.names),
    )
    topics = [s.topic for s in config.sensors]
    counted = []

    def plain() -> None:
        result = run_log(config, args.bag, sink=lambda e: None)
        counted.append(result.estimate_count)

    view_class = ViewSession if args.in_process else ViewProcess

    def children_cpu() -> float:
        usage = resource.getrusage(resource.RUSAGE_CHILDREN)
        return usage.ru_utime + usage.ru_stime

    def with_view(
        options: ViewOptions, *, client: str | None = None
    ) -> tuple[float, float, float, float]:
        child_cpu = children_cpu()
        with view_class(frames, options, topics=topics, fixes=args.bag) as session:
            reader = None
            if client is not None and session.url is not None:
                reader = subprocess.Popen(
                    [sys.executable, __file__, "--client", session.url, "--skip", client],
                    stdout=subprocess.PIPE,
                    text=True,
                    env=dict(os.environ),
                )
                session.wait_for_client()
            started, cpu = time.perf_counter(), time.process_time()
            run_log(config, args.bag, sink=session.estimate, on_outcome=session.outcome)
            session.finish()
            wall, cpu = time.perf_counter() - started, time.process_time() - cpu
            session.close()
            view_cpu = children_cpu() - child_cpu  # the view's process (joined), not the client
            client_cpu = 0.0
            if reader is not None:
                out, _ = reader.communicate(timeout=120)
                frames_read = int(out.strip() or 0)
                client_cpu = children_cpu() - child_cpu - view_cpu
                print(f"  (the client read {frames_read} message frames)", file=sys.stderr)
        return wall, cpu, view_cpu, client_cpu

    plain()  # warm-up: the kernels compile
    Row = tuple[str, tuple[float, float, float, float]]
    rows: list[Row] = [("roboloc run, no view", _timed(plain))]
    server = ServerAddress("127.0.0.1", 0)
    waiting = ViewOptions(address=server, linger_s=0, wait_s=60.0)
    rows.append(("--foxglove, no client", with_view(ViewOptions(address=server, linger_s=0))))
    rows.append(("--foxglove, a client on every channel", with_view(waiting, client="")))
    rows.append(
        (
            "--foxglove, a client on all but measurements",
            with_view(waiting, client="/roboloc/measurements/"),
        )
    )
    with tempfile.TemporaryDirectory() as tmp:
        mcap = Path(tmp) / "view.mcap"
        rows.append(("--view-mcap", with_view(ViewOptions(mcap_path=mcap))))
        size = mcap.stat().st_size

    wall0, cpu0, _, _ = rows[0][1]
    where = "in the run's process" if args.in_process else "in a process of its own"
    print(
        f"{Path(args.bag).name}: {counted[-1]} estimates; view MCAP {size / 1e6:.1f} MB; "
        f"the view {where}"
    )
    print(
        f"{'mode':46s} {'wall s':>7s} {'overhead':>9s} {'run CPU s':>9s} {'overhead':>9s} "
        f"{'view CPU s':>10s} {'client CPU s':>12s}"
    )
    for name, (wall, cpu, view_cpu, client_cpu) in rows:
        print(
            f"{name:46s} {wall:7.2f} {100.0 * (wall - wall0) / wall0:+8.1f}% "
            f"{cpu:9.2f} {100.0 * (cpu - cpu0) / cpu0:+8.1f}% {view_cpu:10.2f} "
            f"{client_cpu:12.2f}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
