"""See a run: its estimate, covariance, measurements, GPS fixes and warnings in Foxglove.

:class:`~roboloc.view.sink.FoxgloveView` turns a run's outputs into Foxglove messages (the
schemas of foxglove-sdk, and JSON for what has none); :class:`~roboloc.view.session.ViewSession`
serves them over Foxglove's WebSocket protocol and/or writes them into an MCAP file;
:func:`~roboloc.view.playback.serve_log` plays a recorded log (and trajectories) the same way.
foxglove-sdk is the optional ``view`` extra (``pip install 'roboloc[view]'``), imported only
when a view is opened.  See docs/view.md.
"""

from __future__ import annotations

from roboloc.view._sdk import INSTALL_HINT, require_foxglove
from roboloc.view.server import ServerAddress, parse_address
from roboloc.view.session import ViewOptions, ViewSession
from roboloc.view.sink import TOPICS, FoxgloveView, ViewFrames, channel_key

__all__ = [
    "INSTALL_HINT",
    "TOPICS",
    "FoxgloveView",
    "ServerAddress",
    "ViewFrames",
    "ViewOptions",
    "ViewSession",
    "channel_key",
    "parse_address",
    "require_foxglove",
]
