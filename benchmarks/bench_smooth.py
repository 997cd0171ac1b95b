"""What smoothing costs: RTS and batch time against the filter's, and RTS memory for an hour.

Prints one table:

* MRCLAM ds6 robot 1 (converted into a temporary folder): the wall time of ``run_log`` (the
  filter alone), of ``smooth_log`` with ``rts`` (forward pass with the recorder, then the
  backward pass) and with ``batch`` (the same, then the full-log optimisation), each after a
  warm-up run on a short simulated log so that no kernel is compiled inside the timings, and
  the process's CPU time of each (``time.process_time``: what the run needs of one core, the
  figure that means something when other jobs share the machine and stretch the wall time).
  The issue's targets: RTS adds at most 1x the filter's own time; batch under 60 s.
* An hour of 100 Hz predictions on the peer's 15 variables (odometry twist at 100 Hz and a
  position fix at 1 Hz, generated in memory and fused by the EKF with a recorder attached, no
  log file): the recorder's memory, and the peak memory (``tracemalloc``) of the forward pass
  and of the RTS backward pass keeping every smoothed state (the worst case: ``roboloc smooth``
  keeps only the states of its estimates, one per timer tick).  Target: under 2 GiB.  The
  last row is the process's peak resident memory (``ru_maxrss``) over the whole benchmark, the
  MRCLAM runs included: an upper bound of what the hour needs outside tracemalloc's count.

Each target row says "met" or "not met" for the CPU time and for the wall time (the wall time
is stretched when other jobs share the machine: compare the CPU figures then).

Nothing is asserted.  Run: ``.venv/bin/python benchmarks/bench_smooth.py``.
"""

from __future__ import annotations

import gc
import resource
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np

from roboloc.config import load_filter_config
from roboloc.core.ekf import Ekf
from roboloc.core.measurement import Measurement
from roboloc.core.process import Omnidirectional
from roboloc.core.smoother import StepRecorder, rts_smooth
from roboloc.datasets import convert_mrclam
from roboloc.localize.runner import run_log
from roboloc.localize.smooth import smooth_log
from roboloc.sim import get_scenario, simulate, write_log

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
GIB = 1024.0**3


def _met(ok: bool) -> str:
    return "met" if ok else "not met"


def _warm_up(folder: Path) -> None:
    log = folder / "warm.bag"
    write_log(log, simulate(get_scenario("spin_up"), np.random.default_rng(1)))
    config = load_filter_config(EXAMPLES / "sim" / "spin_up.yaml")
    smooth_log(config, log, method="batch")


def _mrclam_rows(folder: Path) -> list[str]:
    source = DATA / "mrclam_ds6"
    if not source.exists():
        return [f"| MRCLAM ds6 robot 1 | skipped: {source} not found | | |"]
    conv = convert_mrclam(source, 1, folder / "mrclam")
    config = load_filter_config(conv.config)
    started, cpu = time.perf_counter(), time.process_time()
    run_log(config, conv.log)
    filter_s = time.perf_counter() - started
    filter_cpu = time.process_time() - cpu
    row = f"| MRCLAM ds6 robot 1 | filter (run_log) | {filter_s:.1f} s | CPU {filter_cpu:.1f} s |"
    rows = [row]
    for method in ("rts", "batch"):
        started, cpu = time.perf_counter(), time.process_time()
        result = smooth_log(config, conv.log, method=method)
        wall = time.perf_counter() - started
        used = time.process_time() - cpu
        info = result.extra["smoothing"]
        if not isinstance(info, dict):
            raise TypeError(f"smooth_log gave no smoothing record. Got {info!r}.")
        backward = float(info["backward_s"])
        forward = wall - backward
        note = (
            f"CPU {used:.1f} s, adds {(used - filter_cpu) / filter_cpu:.2f}x the filter's; wall: "
            f"forward pass with recorder {forward:.1f} s, backward {backward:.1f} s, "
            f"adds {wall - filter_s:.1f} s = {(wall - filter_s) / filter_s:.2f}x the filter"
        )
        if method == "batch":
            note += (
                f"; {info['iterations']} iterations; target < 60 s: CPU {_met(used < 60.0)}, "
                f"wall {_met(wall < 60.0)}"
            )
        else:
            cpu_ratio = (used - filter_cpu) / filter_cpu
            wall_ratio = (wall - filter_s) / filter_s
            note += f"; target <= 1x: CPU {_met(cpu_ratio <= 1.0)}, wall {_met(wall_ratio <= 1.0)}"
        rows.append(f"| | smooth_log {method} | {wall:.1f} s | {note} |")
    return rows


def _hour_rows(hours: float = 1.0, rate_hz: float = 100.0) -> list[str]:
    rng = np.random.default_rng(7)
    Q = np.eye(15) * 0.01
    ekf = Ekf(process_noise=Q, initial_covariance=np.eye(15))
    recorder = StepRecorder(measurements=False)
    ekf.observer = recorder
    twist_R = np.diag([0.01, 0.01, 0.01, 0.001, 0.001, 0.001])
    fix_R = np.diag([0.5, 0.5, 0.5])
    steps = int(hours * 3600.0 * rate_hz)
    every = int(rate_hz)
    noise = rng.normal(scale=0.05, size=(steps, 6))
    gc.collect()
    tracemalloc.start()
    started = time.perf_counter()
    for k in range(steps):
        t = 1.0 + k / rate_hz
        z = np.array([1.0, 0.0, 0.0, 0.0, 0.0, 0.1]) + noise[k]
        ekf.process(Measurement.create("twist", "/odom", t, [6, 7, 8, 9, 10, 11], z, twist_R))
        if k % every == 0:
            p = np.array([np.cos(0.1 * t), np.sin(0.1 * t), 0.0]) * 10.0
            ekf.process(Measurement.create("fix", "/fix", t, [0, 1, 2], p, fix_R))
    forward_s = time.perf_counter() - started
    recorder.finish(ekf.last_measurement_time, ekf.x, ekf.P)
    stored = recorder.nbytes
    _, forward_peak = tracemalloc.get_traced_memory()
    started = time.perf_counter()
    kept = rts_smooth(recorder.segments[0], Omnidirectional())  # every state: the worst case
    backward_s = time.perf_counter() - started
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    label = f"{hours:g} h at {rate_hz:g} Hz ({recorder.steps} steps, 15 variables)"
    per_step = recorder.segments[0].steps.bytes_per_step
    worst = max(peak, forward_peak)
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024.0  # KiB on Linux
    return [
        f"| {label} | recorder | {stored / GIB:.2f} GiB | {per_step} B a step |",
        f"| | peak, forward pass | {forward_peak / GIB:.2f} GiB | {forward_s:.0f} s traced |",
        f"| | peak, forward + backward pass | {worst / GIB:.2f} GiB | "
        f"{len(kept)} states kept, backward {backward_s:.0f} s traced; target < 2 GiB: "
        f"{_met(worst < 2.0 * GIB)} |",
        f"| | peak resident memory of the process | {rss / GIB:.2f} GiB | ru_maxrss over the "
        f"whole benchmark (MRCLAM runs included); target < 2 GiB: {_met(rss < 2.0 * GIB)} |",
    ]


def main() -> int:
    print("| case | what | measured | notes |")
    print("|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        _warm_up(folder)
        for row in _mrclam_rows(folder):
            print(row, flush=True)
    for row in _hour_rows():
        print(row, flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
