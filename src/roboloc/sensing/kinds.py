"""The record each sensor kind reads: the kinds' table joined with the records' message types.

:data:`~roboloc.config.sensor_kinds.SENSOR_TABLE` names each kind's ROS message type;
:data:`~roboloc.sensing.messages.SENSOR_RECORD_TYPES` gives the record of each type.  The
sensor pipeline checks a message against :data:`RECORD_OF_KIND`, and the localizer routes
:data:`MODEL_RECORD_TYPES` to the model sensors and :data:`DIRECT_RECORD_TYPES` to the
pipeline's direct measurements.
"""

from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType

from roboloc.config.sensor_kinds import SENSOR_TABLE
from roboloc.errors import ConfigError
from roboloc.sensing.messages import SENSOR_RECORD_TYPES

__all__ = ["DIRECT_RECORD_TYPES", "MODEL_RECORD_TYPES", "RECORD_OF_KIND"]


def _record_of_kind() -> dict[str, type]:
    found: dict[str, type] = {}
    for spec in SENSOR_TABLE.values():
        record = SENSOR_RECORD_TYPES.get(spec.message_type)
        if record is None:
            raise ConfigError(
                f"The sensor kind {spec.kind!r} reads {spec.message_type}, which has no record in "
                "roboloc.sensing.messages.SENSOR_RECORD_TYPES."
            )
        found[spec.kind] = record
    return found


#: The record class a sensor of each kind reads, by kind.
RECORD_OF_KIND: Mapping[str, type] = MappingProxyType(_record_of_kind())


def _records(model: bool) -> tuple[type, ...]:
    kinds = (spec.kind for spec in SENSOR_TABLE.values() if spec.model == model)
    return tuple(dict.fromkeys(RECORD_OF_KIND[kind] for kind in kinds))


#: Records that measurement models consume (range, range-bearing, wheel speeds).
MODEL_RECORD_TYPES: tuple[type, ...] = _records(True)
#: Records the pipeline turns into direct measurements of state variables.
DIRECT_RECORD_TYPES: tuple[type, ...] = _records(False)
