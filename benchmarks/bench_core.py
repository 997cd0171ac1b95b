"""Per-step cost of the EKF core against filterpy, and end-to-end speed: the peer's bags, a
simulated hour of a 200 Hz IMU and 50 Hz wheel odometry (real-time factor and peak memory of 10
and 60 minute logs), and the start of the command line (``roboloc --help``, ``roboloc run``).

Prints a table with the peer's figures beside where known; nothing here is asserted (targets
are in the README).  Run: ``make bench``.  The simulated logs are written to a temporary folder
(MCAP: read in constant memory, unlike a ROS 1 bag, whose index rosbags holds; about 400 MB
per hour) and removed after.
"""

from __future__ import annotations

import math
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np

from roboloc.core.ekf import Ekf
from roboloc.core.imu_ekf import ImuEkf
from roboloc.core.layout import (
    OMNI_3D,
    OMNI_3D_ANGULAR_ACCELERATION,
    PLANAR_ACCELERATION,
    BiasState,
    StateLayout,
)
from roboloc.core.measurement import Measurement
from roboloc.core.motion import transition, transition_jacobian
from roboloc.core.state import STATE_SIZE
from roboloc.core.strapdown import ImuSample
from roboloc.sensing.messages import (
    ImuMsg,
    OdometryMsg,
    PoseWithCovariance,
    TransformMsg,
    TwistWithCovariance,
)

REPEATS = 7
STEPS = 5000
DT = 0.02
DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "robot_localization"


def median_us(step: Callable[[], None]) -> float:
    """Median microseconds per call of ``step`` over REPEATS runs of STEPS calls, after warm-up."""
    for _ in range(200):  # warm-up (compilation, caches)
        step()
    runs = []
    for _ in range(REPEATS):
        t0 = time.perf_counter()
        for _ in range(STEPS):
            step()
        runs.append((time.perf_counter() - t0) / STEPS * 1e6)
    return statistics.median(runs)


def measurement(m: int) -> Measurement:
    """A fixed m-variable direct measurement (twist and acceleration, or the whole state)."""
    idx = np.arange(6, 6 + m) if m <= 9 else np.arange(m)
    rng = np.random.default_rng(m)
    return Measurement.create("bench", "/bench", 0.0, idx.astype(np.int64), rng.normal(0, 0.01, m),
                       np.eye(m) * 0.01)  # fmt: skip


def bench_roboloc(m: int) -> float:
    Q = np.eye(STATE_SIZE) * 0.01
    ekf = Ekf(process_noise=Q, initial_covariance=np.eye(STATE_SIZE))
    ekf.initialized = True
    meas = measurement(m)

    def step() -> None:
        ekf.predict(DT)
        ekf.correct(meas)

    return median_us(step)


#: What wheel odometry gives a planar robot, and what two_d_mode adds to it (as zeros)
TWIST = ("vx", "vy", "vyaw")
PINNED = ("z", "roll", "pitch", "vz", "vroll", "vpitch", "az")


def bench_layout(layout: StateLayout, names: tuple[str, ...]) -> float:
    """predict + correct of a measurement of ``names`` on a filter of ``layout``."""
    n = layout.size
    ekf = Ekf(process_noise=np.eye(n) * 0.01, initial_covariance=np.eye(n), layout=layout)
    ekf.initialized = True
    idx = np.sort(layout.indices(names))
    meas = Measurement.create(
        "bench", "/bench", 0.0, idx, np.zeros(idx.size), np.eye(idx.size) * 0.01
    )

    def step() -> None:
        ekf.predict(DT)
        ekf.correct(meas)

    return median_us(step)


def bench_imu_driven() -> float:
    """The IMU-driven model over 21 variables (the peer's 15 and an IMU's gyro and
    accelerometer biases): predict, take an IMU sample, correct with a twist."""
    biases = [BiasState(f"imu0_{k}_bias_{a}", variance=1e-4) for k in ("gyro", "accel")
              for a in "xyz"]  # fmt: skip
    # the sample's stamp stays 0: no timeout, so every step is driven by the IMU (not the
    # motion-model fallback)
    ekf = ImuEkf(process_noise=np.eye(15) * 0.01, initial_covariance=np.eye(15), biases=biases,
                 imu_timeout=1e9)  # fmt: skip
    ekf.initialized = True
    rng = np.random.default_rng(21)
    sample = ImuSample(
        source="bench", topic="/imu", stamp=0.0, gyro=rng.normal(0.0, 0.1, 3),
        accel=np.array([0.1, -0.2, 9.8]), gyro_variance=np.full(3, 1e-5),
        accel_variance=np.full(3, 1e-3),
    )  # fmt: skip
    idx = np.sort(ekf.layout.indices(TWIST))
    meas = Measurement.create(
        "bench", "/bench", 0.0, idx, np.zeros(idx.size), np.eye(idx.size) * 0.01
    )

    def step() -> None:
        ekf.predict(DT)
        ekf.fuse_imu(sample)
        ekf.correct(meas)

    return median_us(step)


def bench_filterpy(m: int) -> float | None:
    try:
        from filterpy.kalman import ExtendedKalmanFilter
    except ImportError:
        return None

    class _Model(ExtendedKalmanFilter):  # type: ignore[misc]
        def predict_x(self, u: object = 0) -> None:
            state = np.asarray(getattr(self, "x"), dtype=np.float64)  # noqa: B009
            setattr(self, "x", transition(state.ravel(), DT).reshape(-1, 1))  # noqa: B010

    f = _Model(dim_x=STATE_SIZE, dim_z=m)
    f.Q = np.eye(STATE_SIZE) * 0.01 * DT
    meas = measurement(m)
    H = np.zeros((m, STATE_SIZE))
    H[np.arange(m), meas.indices] = 1.0
    z = meas.z.reshape(-1, 1)

    def step() -> None:
        f.F = transition_jacobian(f.x.ravel(), DT)
        f.predict()
        f.update(z, lambda x: H, lambda x: H @ x, R=meas.R)

    return median_us(step)


def bench_bag() -> tuple[float, float, float] | None:
    """test1.bag in-process: median wall s, real-time factor, median CPU s of 3 runs."""
    config_path = DATA / "config" / "noetic_test_ekf_localization_node_bag1.test"
    bag = DATA / "test1.bag"
    if not bag.exists():
        return None
    from roboloc.config import load_filter_config
    from roboloc.localize.runner import run_log

    config = load_filter_config(config_path)
    run_log(config, bag)  # warm-up
    walls, cpus = [], []
    for _ in range(3):
        cpu0 = time.process_time()
        result = run_log(config, bag)
        cpus.append(time.process_time() - cpu0)
        walls.append(result.wall_s)
    wall = statistics.median(walls)
    return wall, result.data_duration_s / wall, statistics.median(cpus)


#: the simulated long log: a 200 Hz IMU and 50 Hz wheel odometry of a robot driving circles
IMU_HZ = 200
ODOM_HZ = 50
LONG_CONFIG = """
frequency: 30
two_d_mode: true
odom0: /odom
odom0_config: [false, false, false, false, false, false,
               true, true, false, false, false, true,
               false, false, false]
imu0: /imu
imu0_config: [false, false, false, false, false, true,
              false, false, false, false, false, true,
              true, false, false]
imu0_remove_gravitational_acceleration: true
"""


def long_log_messages(minutes: float, seed: int = 17) -> Iterator[tuple[str, int, object]]:
    """A robot on a 10 m circle at 1 m/s for ``minutes``: its IMU (``imu_link``, 20 cm ahead
    of ``base_link``) and its wheel odometry with white noise, generated as they are written
    (constant memory whatever the length)."""
    rng = np.random.default_rng(seed)
    start = 1_700_000_000 * 10**9
    speed, rate = 1.0, 0.1
    mount = TransformMsg(stamp_ns=start, parent_frame="base_link", child_frame="imu_link",
                         translation=np.array([0.2, 0.0, 0.0]),
                         q_xyzw=np.array([0.0, 0.0, 0.0, 1.0]), static=True)  # fmt: skip
    yield "/tf_static", start, [mount]
    per_odom = IMU_HZ // ODOM_HZ
    cov3 = np.eye(3)
    for k in range(int(minutes * 60 * IMU_HZ)):
        stamp = start + k * (10**9 // IMU_HZ)
        t = k / IMU_HZ
        yaw = rate * t
        noise = rng.normal(0.0, 1.0, 6)
        yield "/imu", stamp + 200_000, ImuMsg(
            stamp_ns=stamp, frame_id="imu_link",
            q_xyzw=np.array([0.0, 0.0, math.sin(yaw / 2) , math.cos(yaw / 2)]),
            orientation_covariance=cov3 * 1e-4,
            angular_velocity=np.array([0.0, 0.0, rate]) + 0.01 * noise[:3],
            angular_velocity_covariance=cov3 * 1e-4,
            linear_acceleration=np.array([0.0, speed * rate, 9.80665]) + 0.05 * noise[3:],
            linear_acceleration_covariance=cov3 * 2.5e-3,
        )  # fmt: skip
        if k % per_odom == 0:
            twist = np.array([speed, 0.0, 0.0]) + 0.02 * rng.normal(0.0, 1.0, 3)
            yield "/odom", stamp + 500_000, OdometryMsg(
                stamp_ns=stamp, frame_id="odom", child_frame_id="base_link",
                pose=PoseWithCovariance(position=np.zeros(3), q_xyzw=np.array([0.0, 0, 0, 1]),
                                        covariance=np.eye(6)),
                twist=TwistWithCovariance(linear=np.array([twist[0], twist[1], 0.0]),
                                          angular=np.array([0.0, 0.0, rate + twist[2]]),
                                          covariance=np.eye(6) * 4e-4),
            )  # fmt: skip


#: run in a fresh interpreter: replay a log with the estimates streamed away (as ``roboloc
#: run -o`` does), print the wall time, the data's duration and the peak resident memory.
#: The peak is the process's own high-water mark (VmHWM): Linux carries ``ru_maxrss`` over
#: from the forking parent through exec, so getrusage would report the benchmark's own size.
_REPLAY = """
import resource, sys
from roboloc.config import load_filter_config
from roboloc.localize.runner import run_log
count = [0]
def sink(estimate):
    count[0] += 1
config = load_filter_config(sys.argv[1])
start = resource.getrusage(resource.RUSAGE_SELF)
result = run_log(config, sys.argv[2], sink=sink)
end = resource.getrusage(resource.RUSAGE_SELF)
cpu = end.ru_utime + end.ru_stime - start.ru_utime - start.ru_stime
with open("/proc/self/status") as status:
    peak_kb = next(int(line.split()[1]) for line in status if line.startswith("VmHWM:"))
print(result.wall_s, result.data_duration_s, peak_kb / 1024, cpu, count[0])
"""


def bench_long_logs(folder: Path) -> list[tuple[float, float, float, float, float]]:
    """(minutes, wall s, real-time factor, peak RSS MB, CPU s) of the 10 and 60 minute logs.

    Each replay runs in a fresh interpreter, numba's compilation cache warm (as after a first
    run), so the peak memory is the replay's own."""
    from roboloc.io import write_records

    config = folder / "long.yaml"
    config.write_text(LONG_CONFIG)
    out = []
    for minutes in (10.0, 60.0):
        log = folder / f"long{minutes:.0f}.mcap"
        write_records(log, long_log_messages(minutes))
        done = subprocess.run([sys.executable, "-c", _REPLAY, str(config), str(log)],
                              capture_output=True, text=True, check=True)  # fmt: skip
        wall, duration, peak, cpu, _count = (float(v) for v in done.stdout.split())
        out.append((minutes, wall, duration / wall, peak, cpu))
        log.unlink()
    return out


def _wall(command: list[str], repeats: int) -> float:
    """Median wall seconds of running ``command`` (a fresh interpreter each time)."""
    walls = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        subprocess.run(command, capture_output=True, check=False)
        walls.append(time.perf_counter() - t0)
    return statistics.median(walls)


def bench_command_line() -> tuple[float, float | None]:
    """``roboloc --help`` and ``roboloc run`` of the peer's test2.bag (None: bag absent)."""
    cli = [sys.executable, "-m", "roboloc.cli"]
    help_s = _wall([*cli, "--help"], 5)
    bag = DATA / "test2.bag"
    if not bag.exists():
        return help_s, None
    config = DATA / "config" / "noetic_test_ekf_localization_node_bag2.test"
    return help_s, _wall([*cli, "run", str(config), "--bag", str(bag), "--quiet"], 3)


def main() -> int:
    rows = [("case", "roboloc", "filterpy", "target")]
    for m, target in ((6, "<= 8 us"), (15, "<= 15 us")):
        ours = bench_roboloc(m)
        theirs = bench_filterpy(m)
        rows.append((
            f"predict+correct, {m}-variable measurement (median us)",
            f"{ours:.2f}",
            "n/a" if theirs is None else f"{theirs:.1f}",
            target,
        ))  # fmt: skip
    twist = 0.0
    for label, layout, names in (
        ("15 variables, two_d_mode: twist + 7 pinned zeros", OMNI_3D, TWIST + PINNED),
        ("planar layout (8 variables): twist", PLANAR_ACCELERATION, TWIST),
        ("15 variables: twist", OMNI_3D, TWIST),
        ("18 variables (angular acceleration): twist", OMNI_3D_ANGULAR_ACCELERATION, TWIST),
    ):
        us = bench_layout(layout, names)
        twist = us if names == TWIST and layout is OMNI_3D else twist
        rows.append((f"predict+correct, {label} (median us)", f"{us:.2f}", "", ""))
    imu = bench_imu_driven()
    rows.append((
        "IMU-driven predict+sample+correct, 21 variables (6 biases): twist (median us)",
        f"{imu:.2f}", "", "<= 15 us",
    ))  # fmt: skip
    # the machine's load moves every figure; the ratio to the 15-variable twist row of the same
    # run moves less.  Before the packed kernels (README, Speed): 2.8-3.0x
    rows.append(("  the same, over the 15-variable twist row", f"{imu / twist:.2f}x", "", ""))
    try:
        bag = bench_bag()
    except ImportError:
        bag = None
    if bag is None:
        rows.append(("test1.bag end to end", "skipped: ../shared/data absent", "", ""))
    else:
        wall, rtf, cpu = bag
        # the peer's node replays it in real time: 401 s wall, 6.7 s CPU (README, Speed)
        rows.append(("test1.bag end to end in-process: wall s", f"{wall:.2f}", "401 (CPU 6.7)",
                     "<= 0.26 s"))  # fmt: skip
        rows.append(("test1.bag end to end: real-time factor", f"{rtf:.0f}x", "1x",
                     ">= 1500x"))  # fmt: skip
        # CPU time moves less than wall time with the load of a shared machine
        rows.append(("test1.bag end to end in-process: CPU s", f"{cpu:.2f}", "6.7", ""))
    with tempfile.TemporaryDirectory() as folder:
        for minutes, wall, rtf, peak, cpu in bench_long_logs(Path(folder)):
            label = f"simulated {minutes:.0f} min, 200 Hz IMU + 50 Hz odometry"
            rows.append((f"{label}: wall s", f"{wall:.2f}", "", ""))
            rows.append((f"{label}: CPU s", f"{cpu:.2f}", "", ""))
            rows.append((f"{label}: real-time factor", f"{rtf:.0f}x", "",
                         ">= 300x" if minutes == 60 else ""))  # fmt: skip
            rows.append((f"{label}: peak RSS MB", f"{peak:.0f}", "", "< 500, flat"))
    help_s, run_s = bench_command_line()
    rows.append(("roboloc --help: wall s", f"{help_s:.2f}", "", "< 0.25 s"))
    rows.append((
        "roboloc run test2.bag (CLI included): wall s",
        "skipped: ../shared/data absent" if run_s is None else f"{run_s:.2f}", "", "< 0.8 s",
    ))  # fmt: skip
    widths = [max(len(r[i]) for r in rows) for i in range(4)]
    for k, r in enumerate(rows):
        print("  ".join(c.ljust(w) if i == 0 else c.rjust(w) for i, (c, w) in
                        enumerate(zip(r, widths, strict=True))))  # fmt: skip
        if k == 0:
            print("  ".join("-" * w for w in widths))
    return 0


if __name__ == "__main__":
    sys.exit(main())
