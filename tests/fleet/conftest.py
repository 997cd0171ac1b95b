"""Short simulated logs (12 s each, seeded) for the fleet tests, and a real Dask cluster of
processes on loopback: a ``dask scheduler`` and two ``dask worker`` processes, stopped by PID."""

from __future__ import annotations

import dataclasses
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("distributed")
pytest.importorskip("optuna")

from roboloc.sim import arc, get_scenario, simulate, stop, straight, write_log

ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / "examples" / "sim" / "gradual_turns.yaml"


def short_scenario(turn: float = 0.2) -> object:
    base = get_scenario("gradual_turns")
    return dataclasses.replace(
        base,
        name="short",
        motion=(straight(2.0, 1.0), arc(8.0, 1.0, turn), stop(1.0)),
    )


@pytest.fixture(scope="session")
def fleet_logs(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    """Four short logs of different seeds and turns; each holds its ground truth."""
    folder = tmp_path_factory.mktemp("fleet_logs")
    logs = []
    for seed, turn in zip((1, 2, 3, 4), (0.2, -0.25, 0.15, -0.1), strict=True):
        run = simulate(short_scenario(turn), np.random.default_rng(seed))  # type: ignore[arg-type]
        path = folder / f"log{seed}.bag"
        write_log(path, run)
        logs.append(path)
    return logs


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass
class Cluster:
    address: str
    scheduler: subprocess.Popen[bytes]
    workers: list[subprocess.Popen[bytes]]


def _env() -> dict[str, str]:
    env = dict(os.environ)
    src = str(ROOT / "src")
    env["PYTHONPATH"] = src + os.pathsep + env.get("PYTHONPATH", "")
    return env


def _dask(*args: str) -> subprocess.Popen[bytes]:
    return subprocess.Popen(
        [str(Path(sys.executable).with_name("dask")), *args],
        env=_env(),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )


def _stop(process: subprocess.Popen[bytes]) -> None:
    if process.poll() is None:
        os.kill(process.pid, signal.SIGTERM)
        try:
            process.wait(timeout=15)
        except subprocess.TimeoutExpired:
            os.kill(process.pid, signal.SIGKILL)
            process.wait(timeout=15)


@pytest.fixture
def dask_cluster() -> Iterator[Cluster]:
    """``dask scheduler`` on a free loopback port and two single-thread ``dask worker``
    processes without a nanny (a killed worker stays dead), all stopped by PID afterwards."""
    from distributed import Client

    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    scheduler = _dask("scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard")
    workers: list[subprocess.Popen[bytes]] = []
    try:
        for _ in range(2):
            workers.append(
                _dask(
                    "worker",
                    address,
                    "--nthreads",
                    "1",
                    "--no-nanny",
                    "--no-dashboard",
                    "--host",
                    "127.0.0.1",
                )
            )
        deadline = time.monotonic() + 120
        with Client(address, timeout="60s") as client:  # type: ignore[no-untyped-call]
            while len(client.scheduler_info()["workers"]) < 2:
                if time.monotonic() > deadline:
                    raise RuntimeError("the two dask workers did not register in 120 s")
                time.sleep(0.5)
        yield Cluster(address, scheduler, workers)
    finally:
        for process in [*workers, scheduler]:
            _stop(process)
