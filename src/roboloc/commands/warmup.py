"""``roboloc warmup``: compile the numerical kernels once, after install, into numba's cache.

The filters' kernels are compiled by numba on their first call and cached on disk
(``cache=True``): in the package's ``__pycache__`` folders, or, when those are read only, in
numba's per-user cache (``NUMBA_CACHE_DIR`` moves it).  Without the cache the first command
spends up to a minute compiling; ``roboloc warmup`` pays that once, by running each filter
(EKF, UKF, the IMU-driven EKF, the RTS smoother, the offline runner's compiled fusion loop)
over a few seconds of a simulated robot.
"""

from __future__ import annotations

import argparse

__all__ = ["FILTERS", "add_arguments", "run"]

_SENSORS = """
frequency: 30
world_frame: map
odom0: /wheel/odom
odom0_config: [false, false, false, false, false, false,
               true, true, false, false, false, true,
               false, false, false]
imu0: /imu/data
imu0_config: [false, false, false, true, true, true,
              false, false, false, true, true, true,
              true, true, true]
imu0_remove_gravitational_acceleration: true
"""
_POSE = """
pose0: /gps/pose
pose0_config: [true, true, false, false, false, false,
               false, false, false, false, false, false,
               false, false, false]
"""

#: what each filter adds to the sensors above
FILTERS: dict[str, str] = {
    "ekf": "",
    "ekf two_d_mode": "two_d_mode: true\n",
    "ukf": "filter_type: ukf\n",
    "imu-driven ekf": "process_model: imu\nprocess_model_imu: imu0\n",
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.description = (
        "Compile the filters' kernels into numba's cache, so that the first real command does "
        "not spend up to a minute compiling: run it once after installing or upgrading."
    )
    parser.add_argument("--quiet", "-q", action="store_true", help="print nothing")


def run(args: argparse.Namespace) -> int:
    import tempfile
    import time
    from pathlib import Path

    import numpy as np

    from roboloc.config import load_filter_config
    from roboloc.localize.runner import run_log
    from roboloc.localize.smooth import smooth_log
    from roboloc.sim import Scenario, arc, simulate, straight, write_log

    start = time.perf_counter()
    scenario = Scenario(
        name="warmup",
        description="A few seconds of driving and turning, to compile the kernels.",
        motion=(straight(2.0, 1.0), arc(3.0, 1.0, 0.3)),
    )
    with tempfile.TemporaryDirectory() as folder:
        log = Path(folder) / "warmup.mcap"
        write_log(log, simulate(scenario, np.random.default_rng(0)))
        for name, extra in FILTERS.items():
            config_path = Path(folder) / f"{name.replace(' ', '_')}.yaml"
            config_path.write_text(_SENSORS + _POSE + extra)
            config = load_filter_config(config_path)
            result = run_log(config, log)
            if name == "ekf":
                smooth_log(config, log, method="rts")
                # without the pose sensor: the offline runner's compiled fusion loop
                fast_path = Path(folder) / "ekf_odometry_imu.yaml"
                fast_path.write_text(_SENSORS + extra)
                run_log(load_filter_config(fast_path), log)
            if not args.quiet:
                print(f"{name}: {result.fusion.processed} measurements")
    if not args.quiet:
        print(f"kernels compiled and cached in {time.perf_counter() - start:.1f} s")
    return 0
