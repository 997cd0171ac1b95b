"""Several nodes over one log: the peer's dual-filter GPS setup in one offline run.

robot_localization's ``dual_ekf_navsat_example`` runs three nodes: a continuous odom-frame filter
(wheel odometry + IMU), a map-frame filter (the same + GPS) and navsat_transform_node between
them, which turns GPS fixes into ``odometry/gps`` poses in the map frame using the map filter's
own estimate (``odometry/filtered`` remapped).  :func:`run_chain` drives exactly that from one
:class:`~roboloc.config.ChainConfig` over one log, in data time:

* every filter is a :class:`~roboloc.localize.runner.Localizer` and ticks at its own ``frequency``;
* the navsat transform reads the fixes and IMU of the log and the estimate of the filter that fuses
  its ``gps_odometry_topic`` (checked: exactly one filter must, with ``odomN_differential`` off
  and only x, y, z in its ``odomN_config``); its measurements go straight into that filter;
* ``map -> odom`` is computed at every tick of the map filter from the two estimates, as the
  map filter would publish it (``map_from_odom = map_from_base @ inverse(odom_from_base)``).

Topics of the log are matched with or without their leading ``/`` (a relative topic ``imu/data``
of a node in the root namespace is ``/imu/data``).
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np

from roboloc.config import ChainConfig, FilterConfig, SensorConfig
from roboloc.core.fusion import AnyMeasurement, OutcomeCallback
from roboloc.core.measurement import Outcome
from roboloc.core.state import Gaussian
from roboloc.diagnostics import TopicStats
from roboloc.errors import ConfigError, DataError
from roboloc.frames import Transform, TransformTree, estimate_pose, map_from_odom, world_from_base
from roboloc.geo import geodesic_distance_m
from roboloc.io import open_log
from roboloc.localize.runner import (
    Localizer,
    LogPass,
    RunResult,
    StaticTf,
    bounded_ticks,
    replay_log,
)
from roboloc.peer import PEER_POSITION
from roboloc.sensing.kinds import RECORD_OF_KIND
from roboloc.sensing.messages import (
    NAVSAT_STATUS_NO_FIX,
    ImuMsg,
    NavSatFixMsg,
    OdometryMsg,
    TransformMsg,
)
from roboloc.sensing.navsat import GeoTransform, NavSatStats, NavSatTransform
from roboloc.sensing.odometry_history import FixHold
from roboloc.sensing.stamps import StampSanity

__all__ = [
    "ChainResult",
    "GpsResiduals",
    "NavSatResult",
    "format_navsat_summary",
    "gps_residuals",
    "run_chain",
]


def _topic_key(topic: str) -> str:
    return topic.strip().lstrip("/")


@dataclass
class NavSatResult:
    """What the navsat transform did: its transform, counts and outputs."""

    transform: GeoTransform | None
    stats: NavSatStats
    topics: dict[str, TopicStats]
    fixes: list[NavSatFixMsg]
    gps_odometry: list[OdometryMsg]
    outcomes: list[tuple[float, str, float]]
    filtered_gps: list[NavSatFixMsg]
    target_filter: str
    gps_frame: str = "gps"
    lever_arm_m: tuple[float, float, float] | None = None

    @property
    def last_good_fix(self) -> NavSatFixMsg | None:
        """The last fix that had a fix status and a finite position."""
        for fix in reversed(self.fixes):
            values = (fix.latitude_deg, fix.longitude_deg)
            if fix.status > NAVSAT_STATUS_NO_FIX and all(math.isfinite(x) for x in values):
                return fix
        return None


@dataclass
class ChainResult:
    """Every filter's run (as a :class:`~roboloc.localize.runner.RunResult`), the navsat
    transform's and the ``map -> odom`` transforms."""

    filters: dict[str, RunResult]
    navsat: NavSatResult | None
    map_from_odom: list[tuple[float, Transform]]
    data_duration_s: float
    wall_s: float
    messages: int
    output_filter: str = ""
    notes: list[str] = field(default_factory=list)


@dataclass
class _Track:
    """What the chain keeps of one filter: its estimates and the outcomes of watched topics."""

    on_outcome: OutcomeCallback | None = None
    watched: set[str] = field(default_factory=set)
    estimates: list[Gaussian] = field(default_factory=list)
    outcomes: list[tuple[float, str, float]] = field(default_factory=list)

    def outcome(self, measurement: AnyMeasurement, outcome: Outcome) -> None:
        if self.on_outcome is not None:
            self.on_outcome(measurement, outcome)
        if measurement.topic in self.watched:
            self.outcomes.append((measurement.stamp, outcome.status, outcome.nis))


def _gps_consumer(chain: ChainConfig) -> tuple[int, SensorConfig]:
    """The filter (index) and sensor that fuse the navsat output; checked as the peer advises."""
    assert chain.navsat is not None
    wanted = _topic_key(chain.navsat.gps_odometry_topic)
    found = [
        (index, sensor)
        for index, config in enumerate(chain.filters)
        for sensor in config.sensors
        if _topic_key(sensor.topic) == wanted
    ]
    if not found:
        names = ", ".join(c.node_name for c in chain.filters)
        raise ConfigError(
            f"{chain.source}: no filter ({names}) fuses the navsat output "
            f"'{chain.navsat.gps_odometry_topic}'; add it as an odomN topic of the map filter."
        )
    if len(found) > 1:
        users = ", ".join(f"{chain.filters[i].node_name}.{s.name}" for i, s in found)
        raise ConfigError(
            f"{chain.source}: several sensors fuse '{chain.navsat.gps_odometry_topic}' ({users}); "
            "roboloc feeds one filter from the navsat transform."
        )
    index, sensor = found[0]
    node = chain.filters[index].node_name
    if RECORD_OF_KIND[sensor.kind] is not OdometryMsg:
        readers = ", ".join(f"{k}N" for k, r in RECORD_OF_KIND.items() if r is OdometryMsg)
        raise ConfigError(
            f"{chain.source} (node {node}): '{sensor.topic}' carries nav_msgs/Odometry; it must "
            f"be an input that reads it ({readers}), not {sensor.name}."
        )
    if sensor.differential:
        raise ConfigError(
            f"{chain.source} (node {node}): {sensor.name}_differential must be false for the "
            "GPS odometry (a differential GPS pose discards what GPS is for)."
        )
    if any(sensor.update_vector[PEER_POSITION.stop :]):
        raise ConfigError(
            f"{chain.source} (node {node}): {sensor.name}_config fuses more than x, y, z from "
            f"'{sensor.topic}', but GPS odometry carries only a position."
        )
    return index, sensor


def _odom_partner(chain: ChainConfig, target: FilterConfig) -> int | None:
    """The filter whose world frame is the target's odom frame (it gives ``odom -> base``)."""
    for index, config in enumerate(chain.filters):
        if config.world_frame == target.odom_frame and config is not target:
            return index
    return None


def _resolve(log_topics: Iterable[str], wanted: str) -> str | None:
    key = _topic_key(wanted)
    for topic in log_topics:
        if topic == wanted:
            return topic
    for topic in log_topics:
        if _topic_key(topic) == key:
            return topic
    return None


def run_chain(
    chain: ChainConfig,
    log_path: str | os.PathLike[str],
    *,
    static_transforms: Sequence[StaticTf] = (),
    progress: Callable[[int, int], None] | None = None,
    on_outcome: Callable[[str], OutcomeCallback | None] | None = None,
) -> ChainResult:
    """Run the filters and navsat transform of ``chain`` over a log (see the module doc).

    ``on_outcome(node_name)``, if given, returns the per-measurement outcome callback for that
    filter (or None), as :func:`roboloc.localize.runner.run_log` takes one.

    Raises:
        ConfigError: when the navsat output is not fused by exactly one suitable filter.
        DataError: the log cannot be read, or a topic some node needs is not in it.
    """
    started = time.perf_counter()
    statics: list[StaticTf] = [(s.parent, s.child, s.transform) for s in chain.static_transforms]
    statics.extend(static_transforms)
    tracks = [
        _Track(None if on_outcome is None else on_outcome(config.node_name))
        for config in chain.filters
    ]
    nodes = [
        Localizer(
            config,
            static_transforms=statics,
            on_outcome=track.outcome,
            on_estimate=track.estimates.append,
        )
        for config, track in zip(chain.filters, tracks, strict=True)
    ]
    navsat: NavSatTransform | None = None
    target_index: int | None = None
    gps_input = ""
    if chain.navsat is not None:
        target_index, sensor = _gps_consumer(chain)
        gps_input = sensor.topic
        target_config = chain.filters[target_index]
        tree = TransformTree()
        for parent, child, transform in statics:
            tree.add_static(parent, child, transform)
        for spec in target_config.static_transforms:
            tree.add_static(spec.parent, spec.child, spec.transform)
        navsat = NavSatTransform(
            chain.navsat,
            world_frame=target_config.world_frame,
            base_link_frame=target_config.base_link_frame,
            tree=tree,
            hold=FixHold(),
        )
        tracks[target_index].watched.add(gps_input)
    partner = None if target_index is None else _odom_partner(chain, chain.filters[target_index])
    internal = {_topic_key(gps_input)} if navsat is not None else set()
    fixes: list[NavSatFixMsg] = []
    gps_odometry: list[OdometryMsg] = []
    filtered: list[NavSatFixMsg] = []
    map_odom: list[tuple[float, Transform]] = []
    notes: list[str] = []

    with open_log(log_path) as log:
        routes: dict[str, list[tuple[str, object]]] = {}
        for index, node in enumerate(nodes):
            for topic in node.topics:
                if _topic_key(topic) in internal:
                    continue
                found = _resolve(log.topics, topic)
                if found is None:
                    have = ", ".join(sorted(log.topics)) or "no topics"
                    raise DataError(
                        f"Topic {topic!r} of node {chain.filters[index].node_name} "
                        f"({chain.source}) is not in {log.path}; it has: {have}."
                    )
                routes.setdefault(found, []).append((topic, node))
        if navsat is not None and chain.navsat is not None:
            gps_log = _resolve(log.topics, chain.navsat.gps_topic)
            if gps_log is None:
                have = ", ".join(sorted(log.topics)) or "no topics"
                raise DataError(
                    f"The GPS topic {chain.navsat.gps_topic!r} of {chain.navsat.node_name} "
                    f"({chain.source}) is not in {log.path}; it has: {have}. Set gps_topic."
                )
            routes.setdefault(gps_log, []).append(("gps", navsat))
            imu_log = _resolve(log.topics, chain.navsat.imu_topic)
            if imu_log is not None:
                routes.setdefault(imu_log, []).append(("imu", navsat))
            elif chain.navsat.heading_source == "imu":
                raise DataError(
                    f"The IMU topic {chain.navsat.imu_topic!r} of {chain.navsat.node_name} is not "
                    f"in {log.path}; the heading comes from the IMU (set imu_topic, or "
                    "use_odometry_yaw / use_gps_course)."
                )
        periods = [1.0 / c.frequency for c in chain.filters]
        next_ticks = [math.inf] * len(nodes)
        nav_period = 1.0 / chain.navsat.frequency if chain.navsat is not None else math.inf
        nav_next = math.inf

        def tick_until(now: float, first: bool) -> None:
            nonlocal next_ticks, nav_next
            if first:
                next_ticks = [now] * len(nodes)
                nav_next = now
            # one message runs at most MAX_TICKS_PER_MESSAGE ticks of each timer
            for k, node in enumerate(nodes):
                next_ticks[k], skipped = bounded_ticks(next_ticks[k], now, periods[k])
                if skipped:
                    node.skip_ticks(skipped, now)
            if navsat is not None:
                nav_next = bounded_ticks(nav_next, now, nav_period)[0]
            while True:
                index = int(np.argmin(next_ticks))
                t = next_ticks[index]
                if navsat is not None and nav_next <= t and nav_next <= now:
                    if navsat.config.publish_filtered_gps:
                        fix = navsat.filtered_gps()
                        if fix is not None:
                            filtered.append(fix)
                    nav_next += nav_period
                    continue
                if t > now:
                    return
                estimate = nodes[index].tick(t)
                next_ticks[index] = t + periods[index]
                if index == target_index and estimate is not None:
                    if navsat is not None:
                        navsat.add_odometry(estimate)
                        for measurement in navsat.take_released():  # held for this estimate
                            gps_odometry.append(measurement)
                            nodes[index].handle(gps_input, measurement)
                    if partner is not None and tracks[partner].estimates:
                        odom_from_base = world_from_base(tracks[partner].estimates[-1])
                        map_odom.append((t, map_from_odom(estimate, odom_from_base)))

        def handle(topic: str, record: object) -> None:
            for name, consumer in routes.get(topic, ()):
                if isinstance(consumer, Localizer):
                    consumer.handle(name, record)
                elif isinstance(consumer, NavSatTransform):
                    _feed_navsat(consumer, name, topic, record, fixes, gps_odometry, nodes,
                                 target_index, gps_input)  # fmt: skip

        # the stamps of every routed topic are checked once, with the output filter's limits
        stamps = StampSanity.from_config(
            chain.filters[target_index if target_index is not None else -1],
            warn=nodes[0].diagnostics.warn,
        )

        def dropped(topic: str, reason: str, message: str) -> None:
            for name, consumer in routes.get(topic, ()):
                if isinstance(consumer, Localizer):
                    consumer.count_dropped(name, reason, message)
                elif isinstance(consumer, NavSatTransform) and name == "gps":
                    consumer.count_read(consumer.gps_topic)
                    consumer.count_dropped(consumer.gps_topic, reason, message)

        def admit(topic: str, record: object, log_ns: int) -> object | None:
            return stamps.admit(topic, record, log_ns, dropped)

        done = replay_log(
            log,
            list(routes),
            transforms=lambda record: _add_transforms(nodes, navsat, record),
            advance=tick_until,
            handle=handle,
            progress=progress,
            admit=admit,
        )
    results: dict[str, RunResult] = {}
    wall = time.perf_counter() - started
    duration, count = done.data_duration_s, done.messages
    # the chain reports the data span as each filter's log duration
    span = LogPass(messages=count, data_duration_s=duration, log_duration_s=duration)
    for config, node, track in zip(chain.filters, nodes, tracks, strict=True):
        final = node.finish()
        results[config.node_name] = node.run_result(
            track.estimates, final, log_pass=span, wall_s=wall
        )
    nav_result = None
    if navsat is not None and target_index is not None:
        nav_result = NavSatResult(
            transform=navsat.transform,
            stats=navsat.stats,
            topics=navsat.diagnostics.topics,
            fixes=fixes,
            gps_odometry=gps_odometry,
            outcomes=tracks[target_index].outcomes,
            filtered_gps=filtered,
            target_filter=chain.filters[target_index].node_name,
            gps_frame=navsat.gps_frame,
            lever_arm_m=navsat.lever_arm_m(),
        )
        if navsat.transform is None:
            notes.append("the navsat transform never found its datum/heading; no GPS was fused")
    output = chain.filters[target_index if target_index is not None else -1].node_name
    return ChainResult(
        filters=results,
        navsat=nav_result,
        map_from_odom=map_odom,
        data_duration_s=duration,
        wall_s=time.perf_counter() - started,
        messages=count,
        output_filter=output,
        notes=notes,
    )


def _add_transforms(
    nodes: Sequence[Localizer], navsat: NavSatTransform | None, record: list[TransformMsg]
) -> None:
    for node in nodes:
        node.add_transforms(record)
    if navsat is not None:
        navsat.add_transforms(record)


def _feed_navsat(
    navsat: NavSatTransform,
    role: str,
    topic: str,
    record: object,
    fixes: list[NavSatFixMsg],
    gps_odometry: list[OdometryMsg],
    nodes: Sequence[Localizer],
    target_index: int | None,
    gps_input: str,
) -> None:
    if role == "imu":
        if isinstance(record, ImuMsg):
            navsat.add_imu(record)
        return
    navsat.count_read(navsat.gps_topic)
    if not isinstance(record, NavSatFixMsg):
        navsat.count_dropped(
            navsat.gps_topic, "unsupported type", f"{type(record).__name__} messages on {topic}"
        )
        return
    fixes.append(record)
    measurement = navsat.add_fix(record)
    out = navsat.take_released()  # held fixes given up on, older than this one
    if measurement is not None:
        out.append(measurement)
    if target_index is not None:
        for m in out:
            gps_odometry.append(m)
            nodes[target_index].handle(gps_input, m)


# -- figures of merit ---------------------------------------------------------------------------
@dataclass(frozen=True)
class GpsResiduals:
    """The map-frame estimate against the GPS positions it fused.

    ``mahalanobis`` holds, per fused fix, ``sqrt(r^T R^-1 r)`` of the horizontal residual ``r``
    between the estimate at the first tick at or after the fix and the fix's position, with
    ``R`` the fix's own horizontal covariance (not the filter's): 3 means 3 sigma of the fix.
    """

    fused: int
    rejected: int
    mahalanobis: np.ndarray
    horizontal_m: np.ndarray

    @property
    def within_3_sigma(self) -> float:
        return float(np.mean(self.mahalanobis <= 3.0)) if self.mahalanobis.size else math.nan


def gps_residuals(result: ChainResult) -> GpsResiduals:
    """Residuals of the GPS-fed filter against the fixes it fused (see :class:`GpsResiduals`)."""
    nav = result.navsat
    if nav is None:
        raise DataError("The run has no navsat transform, so there are no GPS residuals.")
    estimates = result.filters[nav.target_filter].estimates
    stamps = np.array([e.stamp for e in estimates])
    by_stamp = {round(m.stamp_ns * 1e-9, 9): m for m in nav.gps_odometry}
    maha, horiz = [], []
    fused = rejected = 0
    for stamp, status, _ in nav.outcomes:
        if status == "rejected":
            rejected += 1
            continue
        if status not in ("fused", "initialized"):
            continue
        fused += 1
        msg = by_stamp.get(round(stamp, 9))
        k = int(np.searchsorted(stamps, stamp - 1e-9))
        if msg is None or k >= stamps.size:
            continue
        r = estimate_pose(estimates[k]).position[0:2] - msg.pose.position[0:2]
        R = msg.pose.covariance[0:2, 0:2]
        maha.append(float(np.sqrt(r @ np.linalg.solve(R, r))))
        horiz.append(float(np.hypot(r[0], r[1])))
    return GpsResiduals(fused, rejected, np.array(maha), np.array(horiz))


def format_navsat_summary(result: ChainResult) -> str:
    """The navsat part of a chain's end-of-run summary: heading, datum, what became of the fixes."""
    nav = result.navsat
    if nav is None:
        return "no navsat transform"
    lines = []
    t = nav.transform
    if t is None:
        lines.append("navsat: the datum/heading was never found, so no fix was converted")
    else:
        lines.append(
            f"navsat: heading from {t.source} at t={t.stamp:.3f} s ({t.fixes_used} fix(es)), "
            f"{t.grid}, datum ({t.datum_lat_deg:.7f}, {t.datum_lon_deg:.7f}), "
            f"grid->{nav.target_filter} world yaw {t.yaw_rad:.4f} rad"
        )
        if t.fit_rms_m is not None:
            lines.append(f"navsat: course alignment rms {t.fit_rms_m:.2f} m")
        if t.imu_yaw_offset_rad is not None:
            lines.append(
                "navsat: the IMU heading would have needed yaw_offset "
                f"{t.imu_yaw_offset_rad:.3f} rad for the same alignment"
            )
    raw = {f.frame_id for f in nav.fixes}
    arm = (
        "not known (antenna assumed at the origin)"
        if nav.lever_arm_m is None
        else "(" + ", ".join(f"{v:.3f}" for v in nav.lever_arm_m) + ") m"
    )
    lines.append(
        f"navsat: fix frame id {', '.join(repr(r) for r in sorted(raw)) or '-'} -> "
        f"{nav.gps_frame!r}; lever arm from base_link {arm}"
    )
    s = nav.stats
    gps = next(iter(nav.topics.values()), None)
    dropped = ", ".join(f"{reason}: {n}" for reason, n in gps.dropped.most_common()) if gps else "-"
    lines.append(
        f"navsat: {s.fixes} fixes, {s.converted} converted, {s.jumps_rejected} rejected as "
        f"jumps, dropped: {dropped or '-'}"
    )
    if s.lever_arm_assumed_zero:
        lines.append(
            f"navsat: {s.lever_arm_assumed_zero} fixes without a base_link -> antenna transform "
            "(antenna assumed at the origin)"
        )
    if nav.gps_odometry:
        res = gps_residuals(result)
        if res.mahalanobis.size:
            lines.append(
                f"{nav.target_filter}: GPS fused {res.fused}, rejected by the gate {res.rejected}; "
                f"estimate within 3 sigma of the fused fixes: {100 * res.within_3_sigma:.1f}% "
                f"(median {np.median(res.mahalanobis):.2f}, max {res.mahalanobis.max():.2f} "
                f"sigma; median {np.median(res.horizontal_m):.2f} m)"
            )
    if nav.filtered_gps:
        last = nav.filtered_gps[-1]
        fix = nav.last_good_fix
        gap = ""
        if fix is not None:
            distance = geodesic_distance_m(
                last.latitude_deg, last.longitude_deg, fix.latitude_deg, fix.longitude_deg
            )
            gap = f", {distance:.2f} m from the last fix"
        lines.append(
            f"navsat: {len(nav.filtered_gps)} filtered fixes, last ({last.latitude_deg:.7f}, "
            f"{last.longitude_deg:.7f}){gap}"
        )
    if result.map_from_odom:
        stamp, tf = result.map_from_odom[-1]
        x, y, z = tf.translation
        lines.append(
            f"map->odom at t={stamp:.3f} s: x={x:.3f} y={y:.3f} z={z:.3f} yaw={tf.rpy[2]:.4f}"
        )
    lines.extend(f"note: {note}" for note in result.notes)
    return "\n".join(lines)
