"""Localization: configuration + sensor pipeline + fusion loop, offline and live.

* :mod:`roboloc.localize.runner` -- the :class:`~roboloc.localize.runner.Localizer` and the
  offline runner over a log;
* :mod:`roboloc.localize.chain` -- several filters and a navsat transform over one log;
* :mod:`roboloc.localize.live` -- the live localizer's services, for the ROS node.

Importing this package imports none of its modules: import the one you need.
"""

from __future__ import annotations

__all__ = ["chain", "live", "runner"]
