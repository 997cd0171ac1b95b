"""What a live node needs beyond the offline runner: enable/toggle, reset, set_pose, TF outputs.

:class:`LiveLocalizer` is a :class:`~roboloc.localize.runner.Localizer` (the same configuration,
sensor pipeline, fusion loop and filter) with the state a running node keeps, following the peer's
``RosFilter``:

* ``disabled_at_startup``: until :meth:`LiveLocalizer.enable`, ticks do nothing and incoming
  messages are dropped (counted as "filter disabled");
* :meth:`LiveLocalizer.toggle` (the peer's ``toggle`` service): while off, messages are dropped
  and the state is held (its time follows the clock, so switching back on does not predict
  across the pause);
* :meth:`LiveLocalizer.reset` (``reset``): queue, history, sensor references and filter back to
  the start, uninitialised;
* :meth:`LiveLocalizer.set_pose` (``set_pose``): the state becomes the given pose (transformed
  into the world frame) with zero twist and acceleration, the covariance ``1e-6`` except the pose
  block, which is the message's; queued measurements and history are forgotten and messages
  stamped at or before the new pose are ignored.

Messages that arrive late (after a newer one was fused) are put back in stamp order within a
reorder window, and fused the peer's way, without prediction, beyond it (see
:func:`live_settings`).  A message's stamp is checked against its receive time when the node
gives one (:meth:`LiveLocalizer.handle`), as offline against the log time
(:mod:`roboloc.sensing.stamps`).

It does no ROS I/O; the ROS 1 node (:mod:`roboloc.ros1`) converts messages and drives it.  The
transform outputs of REP-105 are :func:`roboloc.frames.world_from_base` (world_frame = odom: the
odom->base_link transform) and :func:`roboloc.frames.map_from_odom` (world_frame = map, from the
current odom->base_link).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Iterable
from typing import Protocol

import numpy as np

from roboloc.config import FilterConfig
from roboloc.core import _prep_kernels as _prep
from roboloc.core.fusion import AnyMeasurement, FusionSettings, OutcomeCallback
from roboloc.core.measurement import Outcome
from roboloc.core.state import Gaussian
from roboloc.diagnostics import Diagnostics
from roboloc.errors import ConfigError, DataError, FrameError
from roboloc.frames import Transform, TransformTree, rpy_from_matrix
from roboloc.io import to_record
from roboloc.localize.runner import Localizer, StaticTf, settings_from
from roboloc.peer import PEER_ORIENTATION, PEER_POSE, PEER_POSITION, PEER_SIZE
from roboloc.sensing.kinds import RECORD_OF_KIND
from roboloc.sensing.messages import (
    ImuMsg,
    OdometryMsg,
    PoseMsg,
    PoseWithCovariance,
    TwistMsg,
    TwistWithCovariance,
    VelocityCommandMsg,
)
from roboloc.sensing.stamps import StampSanity

__all__ = [
    "DEFAULT_REORDER_WINDOW",
    "SET_POSE_VARIANCE",
    "LiveLocalizer",
    "LiveView",
    "live_settings",
    "warm_up",
]

#: Seconds within which a late message is fused in stamp order (see :class:`LiveLocalizer`).
DEFAULT_REORDER_WINDOW = 0.25
#: The variance set_pose gives every state variable outside the pose block (the peer's 1e-6).
SET_POSE_VARIANCE = 1e-6

_BAD_POSE = {
    _prep.BAD_VALUE: "has a NaN or infinite position",
    _prep.BAD_COVARIANCE: "has a NaN or infinite covariance entry",
    _prep.BAD_NEGATIVE: "has a negative variance",
    _prep.BAD_ASYMMETRIC: "has a covariance that is not symmetric",
}


class LiveView(Protocol):
    """What a live node shows its estimates and measurement outcomes on (``--foxglove``): the
    callbacks ``roboloc run`` gives the runner, then ``finish`` and ``close`` when the node stops.
    :class:`roboloc.view.ViewSession` is one."""

    def estimate(self, estimate: Gaussian) -> None: ...

    def outcome(self, measurement: AnyMeasurement, outcome: Outcome) -> None: ...

    def finish(self) -> None: ...

    def close(self) -> None: ...


def live_settings(config: FilterConfig, reorder_window: float) -> FusionSettings:
    """The fusion settings of a live filter: the configuration's, and without smoothing a
    ``reorder_window``.

    Live, topics arrive with different transport delays (in test2.bag the odometry is logged up
    to 32 ms after its stamp, the IMU on time), so without smoothing a message up to
    ``reorder_window`` late is fused in stamp order by rewinding, and a later one the peer's way:
    at once, correcting without predicting (counted in ``late_corrected``), or dropped with
    ``drop_late_measurements``.  With
    ``smooth_lagged_data`` the configured history applies, as offline.
    """
    settings = settings_from(config)
    if config.smooth_lagged_data:
        return settings
    return dataclasses.replace(
        settings,
        reorder_window=reorder_window,
        late_without_prediction=not config.drop_late_measurements,
    )


def warm_up(config: FilterConfig) -> None:
    """Run every compiled kernel a configuration uses once, on a throwaway copy of the filter.

    The kernels are compiled (or loaded from numba's cache) on first use, which takes from a
    fraction of a second to seconds; a live node calls this before it subscribes, so that its
    first messages are not held up (and dropped from full subscriber queues) meanwhile.  Each
    sensor gets a probe of the record its kind reads
    (:data:`~roboloc.sensing.kinds.RECORD_OF_KIND`) when there is one here: the four records
    the pipeline measures directly; the model sensors are not probed.
    """
    probe = Localizer(config)
    world, base = config.world_frame, config.base_link_frame
    zero3, eye3, eye6 = np.zeros(3), np.eye(3) * 0.01, np.eye(6) * 0.01
    unit_q = np.array([0.0, 0.0, 0.0, 1.0])
    pose = PoseWithCovariance(zero3, unit_q, eye6)
    twist = TwistWithCovariance(zero3, zero3, eye6)
    for k in range(3):
        stamp_ns = (k + 1) * 10_000_000
        probes: dict[type, object] = {
            OdometryMsg: OdometryMsg(stamp_ns, world, base, pose, twist),
            ImuMsg: ImuMsg(stamp_ns, base, unit_q, eye3, zero3, eye3, zero3, eye3),
            PoseMsg: PoseMsg(stamp_ns, world, pose),
            TwistMsg: TwistMsg(stamp_ns, base, twist),
        }
        for sensor in config.sensors:
            record = probes.get(RECORD_OF_KIND[sensor.kind])
            if record is not None:
                probe.handle(sensor.topic, record)
        probe.tick(stamp_ns * 1e-9)
    probe.filter.predict_to(1.0)


class LiveLocalizer(Localizer):
    """A :class:`~roboloc.localize.runner.Localizer` with the peer's live services.

    Args:
        config: the validated filter configuration.
        tree: where frames are looked up; a live node passes one backed by tf2 (its single
            source of truth for frames).  The configuration's static transforms are added to
            it.  Default: a plain :class:`~roboloc.frames.TransformTree`.
        static_transforms: more fixed transforms ``(parent, child, parent_from_child)``.
        diagnostics: where counts and warnings go.
        reorder_window: seconds within which a late message is fused in stamp order (by
            rewinding); 0 fuses every late message the peer's way, without prediction.
        on_outcome, on_estimate: called with each measurement's outcome and each estimate a
            tick makes, as for :class:`~roboloc.localize.runner.Localizer` (a view).
    """

    def __init__(
        self,
        config: FilterConfig,
        *,
        tree: TransformTree | None = None,
        static_transforms: Iterable[StaticTf] = (),
        diagnostics: Diagnostics | None = None,
        reorder_window: float = DEFAULT_REORDER_WINDOW,
        on_outcome: OutcomeCallback | None = None,
        on_estimate: Callable[[Gaussian], None] | None = None,
    ) -> None:
        if not (math.isfinite(reorder_window) and reorder_window >= 0.0):
            raise ConfigError(
                f"The reorder window must be a finite number of seconds >= 0. Got {reorder_window}."
            )
        self.reorder_window = reorder_window
        super().__init__(
            config,
            tree=tree,
            static_transforms=static_transforms,
            diagnostics=diagnostics,
            settings=live_settings(config, reorder_window),
            on_outcome=on_outcome,
            on_estimate=on_estimate,
        )
        self.stamps = StampSanity.from_config(
            config, clock="receive time", warn=self.diagnostics.warn
        )
        self.enabled = not config.disabled_at_startup
        self.processing = True
        self.set_pose_time = -math.inf
        self.last_tick: float | None = None
        self.latest: Gaussian | None = None

    # -- the peer's services ---------------------------------------------------------------------
    def enable(self) -> bool:
        """Start filtering (after ``disabled_at_startup``); False if it was already enabled."""
        was = self.enabled
        self.enabled = True
        return not was

    def toggle(self, on: bool) -> bool:
        """Switch measurement processing on or off; False if it already was as requested."""
        if on == self.processing:
            return False
        self.processing = on
        return True

    def reset(self) -> None:
        """Forget everything: queue, history, sensor references, filter (uninitialised)."""
        super().reset()
        self.set_pose_time = -math.inf
        self.latest = None

    def set_pose(self, pose: PoseMsg, *, now: float | None = None) -> Gaussian:
        """Put the filter at ``pose`` (any frame that transforms into the world frame).

        The state's time is the message stamp, or ``now`` when the message has none.

        Raises:
            DataError: the pose has non-finite values, a bad covariance or an invalid
                quaternion, or it has no time at all.
            FrameError: its frame cannot be transformed into the world frame.
        """
        stamp = pose.stamp_ns * 1e-9 if pose.stamp_ns > 0 else now
        if stamp is None or not math.isfinite(stamp):
            raise DataError("A set_pose message needs a stamp (or a current time).")
        values = np.concatenate((pose.pose.position, np.zeros(3)))
        used = np.ones(6, dtype=np.bool_)  # the message's 6x6 pose covariance, all of it
        code = _prep.check_block(values, pose.pose.covariance, used)
        if code != _prep.OK:
            raise DataError(f"The set_pose pose {_BAD_POSE[code]}; it was ignored.")
        try:
            measured = Transform.from_xyz_quaternion(pose.pose.position, pose.pose.q_xyzw)
        except FrameError as err:
            raise DataError(f"The set_pose pose has an invalid orientation: {err}") from err
        frame = pose.frame_id or self.config.world_frame
        world_from_frame = self.tree.lookup(self.config.world_frame, frame, stamp)
        in_world = world_from_frame @ measured
        # the pose as the peer's 15 quantities, then put on the filter's layout
        x = np.zeros(PEER_SIZE)
        x[PEER_POSITION] = in_world.translation
        x[PEER_ORIENTATION] = rpy_from_matrix(in_world.rotation)
        P = np.eye(PEER_SIZE) * SET_POSE_VARIANCE
        mask = np.zeros(PEER_SIZE, dtype=np.bool_)
        _prep.rotate_block(
            world_from_frame.rotation, pose.pose.covariance, used, PEER_POSE.start, P, mask
        )
        on_layout = (
            self.config.vector_on_layout(x),
            self.config.matrix_on_layout(P, SET_POSE_VARIANCE),
        )
        self.latest = self.set_state(*on_layout, stamp)
        self.set_pose_time = stamp
        return self.latest

    # -- driven by the node ----------------------------------------------------------------------
    def handle_message(self, topic: str, msg: object, msgtype: str, *, received_ns: int) -> int:
        """A live node's message object of ``msgtype`` (rospy or rclpy) received at
        ``received_ns`` (ROS time, 0 before the first /clock): its record handled as
        :meth:`handle` does, an unreadable message counted as dropped, an unstamped velocity
        command stamped at its receipt."""
        try:
            record = to_record(msg, msgtype, topic=topic)
        except DataError as err:
            self.count_dropped(topic, "unreadable message", str(err))
            return 0
        if isinstance(record, VelocityCommandMsg) and not record.stamped:
            record = dataclasses.replace(record, stamp_ns=received_ns)
        # before the first /clock (use_sim_time) there is no receive time to check against
        return self.handle(topic, record, received_ns=received_ns or None)

    def handle(self, topic: str, record: object, *, received_ns: int | None = None) -> int:
        """Queue a message's measurements, unless disabled, toggled off, older than set_pose,
        or, given the time it was received (``received_ns``, ROS time in nanoseconds), stamped
        far from it ("stamp far from receive time", see :mod:`roboloc.sensing.stamps`).

        A command on the control topic always sets the control input, as the peer's
        ``controlCallback`` does.
        """
        if topic == self.control_topic and self.filter.control is not None:
            return super().handle(topic, record)
        if not (self.enabled and self.processing):
            stats = self.diagnostics.stats(topic)
            stats.read += 1
            reason = "filter disabled" if not self.enabled else "processing toggled off"
            stats.dropped[reason] += 1
            return 0
        if received_ns is not None:
            admitted = self.admit(topic, record, received_ns)
            if admitted is None:
                return 0
            record = admitted
        stamp_ns = getattr(record, "stamp_ns", None)
        if isinstance(stamp_ns, int) and 0 < stamp_ns * 1e-9 <= self.set_pose_time:
            self.count_dropped(
                topic,
                "before set_pose",
                f"stamp {stamp_ns * 1e-9:.3f} s is not after the pose set at "
                f"{self.set_pose_time:.3f} s",
            )
            return 0
        return super().handle(topic, record)

    def tick(self, now: float) -> Gaussian | None:
        """One timer tick; returns the estimate to publish (None while disabled/uninitialised)."""
        if not self.enabled:
            return None
        self.last_tick = now
        if not self.processing:
            self.latest = self.hold(now)
            return self.latest
        estimate = super().tick(now)
        if estimate is not None:
            self.latest = estimate
        return estimate

    @property
    def late_corrected(self) -> int:
        """Messages later than the reorder window, fused without prediction (the peer's way)."""
        return self.fusion_stats.late_corrected
