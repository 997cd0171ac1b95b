"""Figures of the dual-EKF GPS run over test1.bag, and the plot of the map-frame track.

    .venv/bin/python examples/gps/report_test1.py [../shared/data/robot_localization] [out.png]

Prints the navsat transform, the GPS-course against IMU-yaw offset statistics, the residuals and
rejected counts, for the example's GPS-course heading and for the peer's IMU heading (with and
without a yaw_offset), and writes the plot of the example's run.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import sys
from pathlib import Path

import numpy as np

from roboloc.config import ChainConfig, load_chain_config
from roboloc.core.state import wrap_angle
from roboloc.frames import matrix_from_quaternion, rpy_from_matrix
from roboloc.geo import LocalTangentPlane
from roboloc.io import open_log
from roboloc.localize.chain import ChainResult, format_navsat_summary, gps_residuals, run_chain
from roboloc.navsat_plot import plot_gps_track
from roboloc.sensing.messages import ImuMsg
from roboloc.sensing.navsat import course_yaw_offsets

EXAMPLE = Path(__file__).with_name("dual_ekf_navsat_test1.yaml")


def heading_vs_track_deg(result: ChainResult) -> float:
    """Median |map yaw - direction of travel of the map estimate| over 1 s steps of >= 1 m."""
    assert result.navsat is not None
    x = np.array([e.x for e in result.filters[result.navsat.target_filter].estimates])
    errors = []
    for i in range(0, len(x) - 30, 15):
        d = x[i + 30, :2] - x[i, :2]
        if np.hypot(d[0], d[1]) >= 1.0:
            errors.append(abs(wrap_angle(math.atan2(d[1], d[0]) - x[i + 15, 5])))
    return math.degrees(float(np.median(errors)))


def imu_offsets(chain: ChainConfig, result: ChainResult, bag: Path) -> None:
    nav = result.navsat
    assert nav is not None
    spec = next(s for s in chain.static_transforms if s.child == "imu_link")
    stamps, yaws = [], []
    with open_log(bag) as log:
        for _, _, record in log.messages(["/imu/data"]):
            if isinstance(record, ImuMsg):
                base = matrix_from_quaternion(record.q_xyzw) @ spec.transform.rotation.T
                stamps.append(record.stamp_ns * 1e-9)
                yaws.append(rpy_from_matrix(base)[2])
    first = nav.fixes[0]
    plane = LocalTangentPlane(first.latitude_deg, first.longitude_deg)
    enu = np.array(
        [plane.enu_from_geodetic(f.latitude_deg, f.longitude_deg)[:2] for f in nav.fixes]
    )
    offsets = course_yaw_offsets([f.stamp_ns * 1e-9 for f in nav.fixes], enu, stamps, yaws)
    low, high = offsets.spread_rad()
    print(
        f"GPS course - IMU yaw (base_link): {offsets.offset_rad.size} steps of >= 1 m, median "
        f"{offsets.median_rad:.3f} rad, mean {np.mean(offsets.offset_rad):.3f}, "
        f"std {np.std(offsets.offset_rad):.3f}, 10-90% [{low:.3f}, {high:.3f}]"
    )
    for start in range(-180, 180, 45):
        degrees = np.degrees(offsets.course_rad)
        chosen = (degrees >= start) & (degrees < start + 45)
        if chosen.any():
            print(
                f"  course {start:4d}..{start + 45:4d} deg: {int(chosen.sum()):3d} steps, "
                f"median offset {np.median(offsets.offset_rad[chosen]):.3f} rad"
            )


def one_line(label: str, result: ChainResult) -> None:
    nav = result.navsat
    assert nav is not None and nav.transform is not None
    res = gps_residuals(result)
    innovation = np.sqrt([nis for _, _, nis in nav.outcomes if math.isfinite(nis)])
    print(
        f"{label}: yaw {nav.transform.yaw_rad:+.3f} rad, fused {res.fused}, gate-rejected "
        f"{res.rejected}, jumps {nav.stats.jumps_rejected}, within 3 sigma "
        f"{100 * res.within_3_sigma:.1f}% (median {np.median(res.mahalanobis):.2f}, max "
        f"{res.mahalanobis.max():.2f}), innovation median {np.median(innovation):.2f} sigma, "
        f"heading vs track {heading_vs_track_deg(result):.1f} deg"
    )


def main() -> int:
    logging.disable(logging.WARNING)
    data = Path(sys.argv[1]) if len(sys.argv) > 1 else Path("../shared/data/robot_localization")
    png = Path(sys.argv[2]) if len(sys.argv) > 2 else Path("test1_gps.png")
    bag = data / "test1.bag"
    chain = load_chain_config(EXAMPLE)
    result = run_chain(chain, bag)
    print(format_navsat_summary(result))
    print(f"wall {result.wall_s:.2f} s for {result.data_duration_s:.1f} s of data")
    imu_offsets(chain, result, bag)
    one_line("gps_course (example)", result)
    assert chain.navsat is not None
    for label, changes in (
        ("imu, yaw_offset 0", {"use_gps_course": False}),
        ("imu, yaw_offset pi/2 (peer example)", {"use_gps_course": False, "yaw_offset": 1.5708}),
    ):
        variant = dataclasses.replace(chain, navsat=dataclasses.replace(chain.navsat, **changes))
        one_line(label, run_chain(variant, bag))
    print(f"plot: {plot_gps_track(result, png)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
