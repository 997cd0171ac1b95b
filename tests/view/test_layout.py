"""The shipped Foxglove layout (docs/view_layout.json) shows channels the view publishes."""

from __future__ import annotations

import json
from pathlib import Path

from roboloc.view import TOPICS

LAYOUT = Path(__file__).resolve().parents[2] / "docs" / "view_layout.json"
PER_TOPIC = ("/roboloc/nis/", "/roboloc/fix/", "/roboloc/measurements/")


def _known(topic: str) -> bool:
    return topic in TOPICS.values() or topic.startswith(PER_TOPIC)


def test_layout_panels_name_published_channels() -> None:
    layout = json.loads(LAYOUT.read_text())
    panels = layout["configById"]
    kinds = {name.split("!")[0] for name in panels}
    assert {"3D", "map", "Plot", "RosOut"} <= kinds
    three_d = next(c for name, c in panels.items() if name.startswith("3D!"))
    assert {"/roboloc/path", "/roboloc/covariance", "/roboloc/pose"} <= set(three_d["topics"])
    topics = [*three_d["topics"]]
    for name, config in panels.items():
        if name.startswith("Plot!"):
            topics += [path["value"].split(".")[0] for path in config["paths"]]
        if name.startswith("map!"):
            topics += [config["followTopic"], *config["topicColors"]]
        if name.startswith("RosOut!"):
            topics.append(config["topicToRender"])
        if name.startswith("RawMessages!"):
            topics.append(config["topicPath"])
    unknown = [t for t in topics if not _known(t)]
    assert not unknown
    # every panel of configById is placed in the layout tree
    placed = json.dumps(layout["layout"])
    assert all(f'"{name}"' in placed for name in panels)
