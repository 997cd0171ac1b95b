"""Perturbed variants of a converted recording: what a user meets on another run of the same
kind (issue 18, item 5; ``benchmarks/bench_datasets.py`` runs them with the unchanged default
configuration).

A variant is a :class:`Perturbation`: a start heading that is off (the configuration's
``initial_state`` yaw moved, its variance widened to the offset squared, as a user who knows
the heading only that well would set it), a bias added to every range, a scale on the
odometry (the linear and angular speeds of every twist and odometry twist, and both wheel
speeds, as a wrong wheel radius makes them), and landmarks or beacons taken away (their
observations removed from the log; the map keeps them).  :func:`perturb_conversion` writes
the perturbed log and configuration next to the originals, in the conversion's folder (a
temporary one in the benchmark), so the map path of the configuration stays valid.  Nothing
in the recording's source files is touched.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path

import yaml

from roboloc.datasets._common import Conversion
from roboloc.errors import DataError
from roboloc.io import open_log, write_records
from roboloc.sensing.messages import (
    LandmarkObservationMsg,
    OdometryMsg,
    RangeObservationMsg,
    TwistMsg,
    TwistWithCovariance,
    WheelSpeedsMsg,
)

__all__ = [
    "STANDARD_VARIANTS",
    "Perturbation",
    "every_other",
    "offset_start_heading",
    "perturb_conversion",
    "perturb_record",
]

#: The index of yaw among the peer's 15 variables (``initial_state``), and of its variance in
#: a diagonal (15) or full (225) ``initial_estimate_covariance``.
_YAW = 5
_PEER = 15


@dataclass(frozen=True, kw_only=True)
class Perturbation:
    """One variant: each field at its default leaves that part as recorded.

    Attributes:
        name: how the variant is shown.
        heading_offset_rad: added to the start heading; its variance becomes at least the
            offset squared.
        range_bias_m: added to every range (range-only and range-bearing observations).
        odometry_scale: multiplies every odometry speed (twist linear and angular, wheels).
        removed_landmarks: landmark or beacon ids whose observations are left out.
    """

    name: str
    heading_offset_rad: float = 0.0
    range_bias_m: float = 0.0
    odometry_scale: float = 1.0
    removed_landmarks: frozenset[str] = frozenset()

    def __post_init__(self) -> None:
        for key in ("heading_offset_rad", "range_bias_m", "odometry_scale"):
            if not math.isfinite(getattr(self, key)):
                raise DataError(f"The '{key}' of a perturbation must be finite. Got "
                                f"{getattr(self, key)}.")  # fmt: skip
        if not self.odometry_scale > 0.0:
            raise DataError(
                "The 'odometry_scale' of a perturbation must be greater than 0. Got "
                f"{self.odometry_scale}."
            )

    @property
    def changes_log(self) -> bool:
        return bool(self.range_bias_m or self.odometry_scale != 1.0 or self.removed_landmarks)


#: The variants of issue 18, item 5 (the landmark removal is added per map:
#: :func:`every_other`).
STANDARD_VARIANTS: tuple[Perturbation, ...] = (
    Perturbation(name="start heading +30 deg", heading_offset_rad=math.radians(30.0)),
    Perturbation(name="start heading -30 deg", heading_offset_rad=math.radians(-30.0)),
    Perturbation(name="start heading +90 deg", heading_offset_rad=math.radians(90.0)),
    Perturbation(name="start heading -90 deg", heading_offset_rad=math.radians(-90.0)),
    Perturbation(name="range bias +0.5 m", range_bias_m=0.5),
    Perturbation(name="odometry scale +5 %", odometry_scale=1.05),
    Perturbation(name="odometry scale -5 %", odometry_scale=0.95),
)


def every_other(ids: Iterable[str]) -> frozenset[str]:
    """Half of the ids: every second one in sorted order (numerically when all are numbers),
    starting with the second, so that what is left is spread over the map."""
    unique = set(ids)
    numeric = all(i.lstrip("-").isdigit() for i in unique)
    ordered = sorted(unique, key=int) if numeric else sorted(unique)
    return frozenset(ordered[1::2])


def _scaled_twist(twist: TwistWithCovariance, scale: float) -> TwistWithCovariance:
    return dataclasses.replace(twist, linear=twist.linear * scale, angular=twist.angular * scale)


def perturb_record(record: object, perturbation: Perturbation) -> object | None:
    """The record as the variant has it, or None when the variant leaves it out."""
    p = perturbation
    if isinstance(record, RangeObservationMsg | LandmarkObservationMsg):
        if record.id in p.removed_landmarks:
            return None
        if p.range_bias_m:
            return dataclasses.replace(record, range=record.range + p.range_bias_m)
        return record
    if p.odometry_scale == 1.0:
        return record
    if isinstance(record, TwistMsg | OdometryMsg):
        return dataclasses.replace(record, twist=_scaled_twist(record.twist, p.odometry_scale))
    if isinstance(record, WheelSpeedsMsg):
        return dataclasses.replace(
            record, left=record.left * p.odometry_scale, right=record.right * p.odometry_scale
        )
    return record


def offset_start_heading(params: Mapping[str, object], offset_rad: float) -> dict[str, object]:
    """Filter parameters with the start heading moved by ``offset_rad`` and its variance at
    least ``offset_rad ** 2`` (the other parameters as given).

    Raises:
        DataError: if ``initial_state`` is not 15 numbers, or ``initial_estimate_covariance``
            not 15 or 225.
    """
    out = dict(params)
    state = list(_numbers(params.get("initial_state", [0.0] * _PEER), "initial_state"))
    if len(state) != _PEER:
        raise DataError(f"The 'initial_state' must hold 15 numbers. Got {len(state)}.")
    state[_YAW] = math.remainder(state[_YAW] + offset_rad, 2.0 * math.pi)
    out["initial_state"] = state
    if "initial_estimate_covariance" in params:
        cov = list(_numbers(params["initial_estimate_covariance"], "initial_estimate_covariance"))
        if len(cov) not in (_PEER, _PEER * _PEER):
            raise DataError(
                f"The 'initial_estimate_covariance' must hold 15 or 225 numbers. Got {len(cov)}."
            )
        at = _YAW if len(cov) == _PEER else _YAW * _PEER + _YAW
        cov[at] = max(cov[at], offset_rad * offset_rad)
        out["initial_estimate_covariance"] = cov
    return out


def _numbers(value: object, key: str) -> Iterator[float]:
    if not isinstance(value, list | tuple):
        raise DataError(f"The '{key}' must be a list of numbers. Got {type(value).__name__}.")
    for item in value:
        if not isinstance(item, int | float) or isinstance(item, bool):
            raise DataError(f"The '{key}' must be a list of numbers. Got {item!r}.")
        yield float(item)


def perturb_conversion(conversion: Conversion, perturbation: Perturbation) -> Conversion:
    """The variant of a conversion: ``log_<slug>.mcap`` and ``config_<slug>.yaml`` written
    into its folder (an unchanged part keeps the original file); truth and map shared.

    Raises:
        DataError: if the files exist already or the configuration is not a ROS 2 parameter
            file of one node.
    """
    spelled = perturbation.name.replace("+", " plus ").replace("-", " minus ")
    slug = "_".join("".join(c if c.isalnum() else " " for c in spelled).split())
    folder = conversion.folder
    log = conversion.log
    if perturbation.changes_log:
        log = folder / f"log_{slug}.mcap"
        if log.exists():
            raise DataError(f"{log} exists already; perturb into a fresh conversion.")
        with open_log(conversion.log) as reader:
            items = [
                (topic, stamp, changed)
                for topic, stamp, record in reader.messages(reader.topics)
                if (changed := perturb_record(record, perturbation)) is not None
            ]
        write_records(log, items)
    config = conversion.config
    if perturbation.heading_offset_rad:
        config = folder / f"config_{slug}.yaml"
        _write_offset_config(conversion.config, config, perturbation.heading_offset_rad)
    return dataclasses.replace(conversion, log=log, config=config)


def _write_offset_config(source: Path, target: Path, offset_rad: float) -> None:
    document = yaml.safe_load(source.read_text(encoding="utf-8"))
    nodes = list(document.items()) if isinstance(document, dict) else []
    if len(nodes) != 1 or not isinstance(nodes[0][1], dict) or "ros__parameters" not in nodes[0][1]:
        raise DataError(f"{source} is not a ROS 2 parameter file of one node.")
    node, body = nodes[0]
    params = offset_start_heading(body["ros__parameters"], offset_rad)
    text = yaml.safe_dump({node: {"ros__parameters": params}}, sort_keys=False, width=100)
    target.write_text(text, encoding="utf-8")
