"""Sensing: from sensor messages to filter measurements.

* :mod:`roboloc.sensing.messages` -- plain records of the ROS messages roboloc consumes;
* :mod:`roboloc.sensing.sensors` -- the sensor pipeline (frames, masks, covariance checks);
* :mod:`roboloc.sensing._model_sensors` -- roboloc's model-based sensors (range, landmark,
  wheel speeds), used by the pipeline;
* :mod:`roboloc.sensing.navsat` -- the navsat transform (GPS fixes into odometry);
* :mod:`roboloc.sensing.stamps` -- time sanity: header stamps against the log (receive) time.

Importing this package imports none of its modules: import the one you need.
"""

from __future__ import annotations

__all__ = ["messages", "navsat", "sensors", "stamps"]
