"""A picture of a GPS run: the map-frame track over the fixes (matplotlib, imported lazily).

matplotlib is optional: :func:`plot_gps_track` imports it (with the non-interactive Agg backend)
only when called and raises :class:`~roboloc.errors.DataError` if it is missing.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from roboloc.errors import DataError
from roboloc.frames import estimate_pose
from roboloc.localize.chain import ChainResult
from roboloc.sensing.messages import NAVSAT_STATUS_NO_FIX

__all__ = ["plot_gps_track"]


def plot_gps_track(
    result: ChainResult, path: str | os.PathLike[str], *, title: str | None = None
) -> Path:
    """Write a PNG of the GPS-fed filter's track over the fixes, all in its world frame.

    Fixes fused by the filter, rejected by its gate, rejected as jumps or used only to find the
    heading are drawn differently; the odom-frame filter's dead reckoning (if the run has one) is
    drawn as it would appear in the map frame at the start (through the first ``map -> odom``).

    Raises:
        DataError: when the run has no navsat transform (or it never found its heading), when
            matplotlib is not installed, or when the file cannot be written.
    """
    nav = result.navsat
    if nav is None or nav.transform is None:
        raise DataError("Nothing to plot: the run has no navsat transform with a known heading.")
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as err:
        raise DataError("Plotting needs matplotlib (pip install matplotlib).") from err

    from roboloc.geo import CartesianGrid

    transform = nav.transform
    grid = CartesianGrid(
        transform.datum_lat_deg,
        transform.datum_lon_deg,
        transform.datum_altitude_m,
        local=transform.zone is None,
        zone=None if transform.zone is None else (transform.zone, transform.northern),
    )
    good = [
        f
        for f in nav.fixes
        if f.status > NAVSAT_STATUS_NO_FIX and np.isfinite([f.latitude_deg, f.longitude_deg]).all()
    ]
    fixes = np.array(
        [
            transform.world_from_cartesian.apply(
                grid.from_geodetic(f.latitude_deg, f.longitude_deg, 0.0)[0]
            )
            for f in good
        ]
    ).reshape(-1, 3)
    fused_stamps = {round(s, 6) for s, status, _ in nav.outcomes if status != "rejected"}
    gated_stamps = {round(s, 6) for s, status, _ in nav.outcomes if status == "rejected"}
    fix_stamps = [round(f.stamp_ns * 1e-9, 6) for f in good]
    fused = np.array([s in fused_stamps for s in fix_stamps], dtype=bool)
    gated = np.array([s in gated_stamps for s in fix_stamps], dtype=bool)
    other = ~(fused | gated)
    estimates = result.filters[nav.target_filter].estimates
    track = np.array([estimate_pose(e).position[0:2] for e in estimates])

    figure, axes = plt.subplots(figsize=(8, 8), dpi=110)
    if other.any():
        axes.plot(*fixes[other, :2].T, "o", ms=3, color="0.6", label="fixes not fused")
    axes.plot(*fixes[fused, :2].T, ".", ms=4, color="tab:blue", label="fixes fused")
    if gated.any():
        axes.plot(*fixes[gated, :2].T, "x", ms=6, color="tab:red", label="fixes rejected (gate)")
    for name, run in result.filters.items():
        if name == nav.target_filter or not run.estimates or not result.map_from_odom:
            continue
        first = result.map_from_odom[0][1]
        odom = np.array([first.apply(estimate_pose(e).position)[:2] for e in run.estimates])
        axes.plot(*odom.T, "--", lw=1, color="tab:green", label=f"{name} (dead reckoning)")
    axes.plot(*track.T, "-", lw=1.5, color="tab:orange", label=f"{nav.target_filter} estimate")
    axes.set_aspect("equal", adjustable="datalim")
    axes.set_xlabel("x (m)")
    axes.set_ylabel("y (m)")
    axes.grid(True, alpha=0.3)
    axes.legend(loc="best", fontsize=8)
    axes.set_title(
        title
        or f"{nav.target_filter}: {len(track)} estimates, heading from {transform.source}, "
        f"{transform.grid}"
    )
    target = Path(path)
    try:
        figure.savefig(target)
    except OSError as err:
        raise DataError(f"Cannot write the plot {target}: {err}") from err
    finally:
        plt.close(figure)
    return target
