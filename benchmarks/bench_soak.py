"""Soak: memory and time must stay flat however long roboloc runs.  Prints tables, asserts nothing.

Part (a), the filter: ``--measurements`` (default 10^7) measurements through one
:class:`~roboloc.localize.runner.Localizer`, from wheel odometry and IMU messages made on the fly
(a robot driving a wide circle; nothing is read from a file or kept), ticked at 30 Hz of data time
as the offline runner ticks it.  Every tenth of the run the process's resident memory (RSS) and the
mean wall and CPU time per measurement since the last sample are printed, then the slope of RSS
and of CPU time over the run (after the first sample, the warm-up): flat is a slope near zero.
CPU time is the one to judge on a shared machine; wall time also measures the other processes.

Part (b), the command: ``roboloc run`` over simulated logs of growing length (``--hours``, default
1, 6 and 24 h of wheel odometry at 30 Hz, the filter at 30 Hz), each written into a temporary
folder by a generator of this script (a log is written message by message, not built in memory)
and run in a child process with ``--output`` a TUM file, whose peak RSS is read from the kernel's
accounting of the child.  The issue's bound for 24 h is 500 MB.

Run: ``make soak`` (the full sizes take about 40 minutes of CPU: some 60 us a measurement in (a),
10 s to write and 50 s to run each hour of log in (b)), or a quick look:
``python benchmarks/bench_soak.py --measurements 1000000 --hours 0.5 2``.
"""

from __future__ import annotations

import argparse
import math
import re
import resource
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import yaml

from roboloc.config import FilterConfig, parse_filter_params
from roboloc.core.state import STATE_NAMES
from roboloc.io import write_records
from roboloc.localize.runner import Localizer
from roboloc.sensing.messages import ImuMsg, OdometryMsg, PoseWithCovariance, TwistWithCovariance

NS_PER_S = 1_000_000_000
START_NS = 1_000 * NS_PER_S  # a log cannot start at 0
FILTER_HZ = 30.0
ODOM_HZ = 30.0
IMU_HZ = 60.0
RADIUS_M = 50.0
SPEED_MPS = 1.0
SAMPLES = 10


def _update_vector(*names: str) -> list[bool]:
    return [name in names for name in STATE_NAMES]


PARAMS: dict[str, object] = {
    "frequency": FILTER_HZ,
    "two_d_mode": True,
    "odom0": "/odom",
    "odom0_config": _update_vector("x", "y", "yaw", "vx", "vyaw"),
    "imu0": "/imu",
    "imu0_config": _update_vector("yaw", "vyaw", "ax"),
}
"""The filter of both parts: wheel odometry (pose and twist) and an IMU, planar."""


def _resident_mib() -> float:
    """The process's resident memory now, MiB (Linux ``/proc/self/statm``)."""
    pages = int(Path("/proc/self/statm").read_text().split()[1])
    return pages * resource.getpagesize() / 2**20


def _slope(x: list[float], y: list[float]) -> float:
    """Least-squares slope of y against x (0 for fewer than two points)."""
    if len(x) < 2:
        return 0.0
    return float(np.polyfit(np.asarray(x), np.asarray(y), 1)[0])


class _Robot:
    """A robot on a circle of RADIUS_M at SPEED_MPS: its wheel odometry and IMU at a time."""

    def __init__(self) -> None:
        self.rate = SPEED_MPS / RADIUS_M
        self.pose_cov = np.diag([0.01, 0.01, 1e-6, 1e-6, 1e-6, 0.001])
        self.twist_cov = np.diag([0.001, 0.001, 1e-6, 1e-6, 1e-6, 0.001])
        self.imu_cov = np.eye(3) * 1e-4
        self.rng = np.random.default_rng(7)

    def odometry(self, stamp_ns: int) -> OdometryMsg:
        t = (stamp_ns - START_NS) / NS_PER_S
        heading = self.rate * t
        noise = self.rng.normal(0.0, 0.01, 3)
        position = np.array(
            [RADIUS_M * math.sin(heading) + noise[0], RADIUS_M * (1 - math.cos(heading)), 0.0]
        )
        yaw = math.remainder(heading + noise[1], math.tau)
        q_xyzw = np.array([0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)])
        return OdometryMsg(
            stamp_ns,
            "odom",
            "base_link",
            PoseWithCovariance(position, q_xyzw, self.pose_cov),
            TwistWithCovariance(
                np.array([SPEED_MPS + noise[2], 0.0, 0.0]),
                np.array([0.0, 0.0, self.rate]),
                self.twist_cov,
            ),
        )

    def imu(self, stamp_ns: int) -> ImuMsg:
        t = (stamp_ns - START_NS) / NS_PER_S
        yaw = math.remainder(self.rate * t, math.tau)
        noise = self.rng.normal(0.0, 0.005, 2)
        return ImuMsg(
            stamp_ns,
            "base_link",
            np.array([0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)]),
            self.imu_cov,
            np.array([0.0, 0.0, self.rate + noise[0]]),
            self.imu_cov,
            np.array([noise[1], SPEED_MPS * self.rate, 0.0]),
            self.imu_cov,
        )


def _stream(robot: _Robot, *, imu: bool = True) -> Iterator[tuple[str, int, object]]:
    """``(topic, stamp_ns, record)`` in time order, for ever: odometry at ODOM_HZ, IMU at IMU_HZ."""
    odom_step = round(NS_PER_S / ODOM_HZ)
    imu_step = round(NS_PER_S / IMU_HZ)
    next_odom = next_imu = START_NS
    while True:
        if not imu or next_odom <= next_imu:
            yield "/odom", next_odom, robot.odometry(next_odom)
            next_odom += odom_step
        else:
            yield "/imu", next_imu, robot.imu(next_imu)
            next_imu += imu_step


# -- (a) one localizer -----------------------------------------------------------------------------
def soak_localizer(config: FilterConfig, measurements: int) -> None:
    """Feed ``measurements`` measurements through one Localizer; print RSS and time samples."""
    localizer = Localizer(config)
    period = 1.0 / config.frequency
    next_tick = START_NS * 1e-9
    every = max(measurements // SAMPLES, 1)
    done = 0
    next_sample = every
    rows: list[tuple[int, float, float, float, float]] = []
    mark_time, mark_cpu, mark_done = time.perf_counter(), time.process_time(), 0
    print(f"(a) {measurements:,} measurements through one Localizer (odometry {ODOM_HZ:g} Hz, "
          f"IMU {IMU_HZ:g} Hz, filter {FILTER_HZ:g} Hz)")  # fmt: skip
    print(f"{'measurements':>14} {'data h':>8} {'RSS MiB':>9} {'wall us/meas.':>14} "
          f"{'CPU us/meas.':>13}")  # fmt: skip
    for topic, stamp_ns, record in _stream(_Robot()):
        clock = stamp_ns * 1e-9
        while next_tick <= clock:  # the runner's timer: every tick due before the message
            localizer.tick(next_tick)
            next_tick += period
        done += localizer.handle(topic, record)
        if done >= next_sample:
            now, cpu = time.perf_counter(), time.process_time()
            wall_us = (now - mark_time) / max(done - mark_done, 1) * 1e6
            cpu_us = (cpu - mark_cpu) / max(done - mark_done, 1) * 1e6
            hours = (stamp_ns - START_NS) / NS_PER_S / 3600
            rows.append((done, hours, _resident_mib(), wall_us, cpu_us))
            print(f"{done:>14,} {hours:>8.2f} {rows[-1][2]:>9.1f} {wall_us:>14.2f} "
                  f"{cpu_us:>13.2f}", flush=True)  # fmt: skip
            mark_time, mark_cpu, mark_done = now, cpu, done
            next_sample += every
            if done >= measurements:
                break
    localizer.finish()
    steady = rows[1:]  # after the first sample (warm-up: imports, compilation, caches)
    x = [r[0] / 1e6 for r in steady]
    rss, cpu_slope = _slope(x, [r[2] for r in steady]), _slope(x, [r[4] for r in steady])
    print(
        f"slope after the first sample: RSS {rss:+.3f} MiB per 10^6 measurements, CPU time "
        f"{cpu_slope:+.3f} us a measurement per 10^6 (wall time follows the machine's load)"
    )
    stats = localizer.topic_stats
    dropped = sum(s.dropped_total for s in stats.values())
    fused = sum(s.fused for s in stats.values())
    print(f"fused {fused:,}, rejected {sum(s.rejected for s in stats.values()):,}, "
          f"dropped {dropped:,}")  # fmt: skip


# -- (b) roboloc run on long logs ------------------------------------------------------------------
def write_log(path: Path, hours: float) -> int:
    """Write ``hours`` of wheel odometry at ODOM_HZ into ``path``; the number of messages."""
    count = round(hours * 3600 * ODOM_HZ)
    stream = _stream(_Robot(), imu=False)
    write_records(path, (next(stream) for _ in range(count)))
    return count


def _high_water_mib(pid: int) -> float | None:
    """``VmHWM`` of a live process (MiB), None once it is gone."""
    try:
        status = Path(f"/proc/{pid}/status").read_text(encoding="ascii")
    except OSError:
        return None
    found = re.search(r"VmHWM:\s+(\d+) kB", status)
    return int(found.group(1)) / 1024 if found else None


def _peak_rss_of(command: list[str]) -> tuple[float, float, float, int]:
    """Run ``command``; its peak RSS (MiB), wall and CPU time (s) and exit code.  The peak is the
    child's own ``VmHWM``, read every 50 ms while it runs (``ru_maxrss`` from ``wait4`` would
    carry this process's high-water mark over fork and exec, as Linux does)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    started = time.perf_counter()
    peak = 0.0
    with tempfile.TemporaryFile() as output:
        child = subprocess.Popen(command, stdout=output, stderr=subprocess.STDOUT)
        while child.poll() is None:
            peak = max(peak, _high_water_mib(child.pid) or 0.0)
            time.sleep(0.05)
    wall = time.perf_counter() - started
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime
    return peak, wall, cpu, child.returncode


def soak_run(hours: list[float], suffix: str) -> None:
    """``roboloc run`` on logs of ``hours``: peak RSS against log length."""
    params = {**PARAMS}
    del params["imu0"], params["imu0_config"]
    print(f"\n(b) roboloc run on simulated {suffix} logs: wheel odometry at {ODOM_HZ:g} Hz, filter "
          f"at {FILTER_HZ:g} Hz, --output a TUM file")  # fmt: skip
    print(f"{'log h':>6} {'messages':>11} {'log MiB':>8} {'write CPU s':>12} {'run s':>7} "
          f"{'run CPU s':>10} {'estimates':>10} {'peak RSS MiB':>13}")  # fmt: skip
    with tempfile.TemporaryDirectory(prefix="roboloc-soak-") as tmp:
        folder = Path(tmp)
        config = folder / "ekf.yaml"
        config.write_text(yaml.safe_dump(params), encoding="utf-8")
        for length in hours:
            log = folder / f"walk{suffix}"
            out = folder / "out.tum"
            started = time.process_time()
            messages = write_log(log, length)
            written = time.process_time() - started
            command = [sys.executable, "-c", "import sys; from roboloc.cli import main; "
                       "sys.exit(main())", "run", str(config), "--bag", str(log),
                       "--output", str(out), "--quiet"]  # fmt: skip
            peak, wall, cpu, code = _peak_rss_of(command)
            estimates = sum(1 for _ in out.open()) - 1 if code == 0 else 0
            size = log.stat().st_size / 2**20
            print(f"{length:>6g} {messages:>11,} {size:>8.0f} {written:>12.0f} {wall:>7.0f} "
                  f"{cpu:>10.0f} {estimates:>10,} {peak:>13.0f}"
                  + ("" if code == 0 else f"  exit {code}"), flush=True)  # fmt: skip
            log.unlink()
            out.unlink(missing_ok=True)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--measurements", type=int, default=10**7,
                        help="measurements through one Localizer (a); 0 skips it")  # fmt: skip
    parser.add_argument("--hours", type=float, nargs="*", default=[1.0, 6.0, 24.0],
                        help="log lengths of part (b), hours; none skips it")  # fmt: skip
    parser.add_argument("--format", choices=[".mcap", ".bag"], default=".mcap",
                        help="the kind of log part (b) writes")  # fmt: skip
    args = parser.parse_args(argv)
    if args.measurements > 0:
        soak_localizer(parse_filter_params(dict(PARAMS), source="bench_soak"), args.measurements)
    if args.hours:
        soak_run(list(args.hours), args.format)
    return 0


if __name__ == "__main__":
    sys.exit(main())
