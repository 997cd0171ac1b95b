"""``python -m roboloc.ros1 [CONFIG] [--node NAME] [name:=value ...]``: the node, for rosrun."""

from __future__ import annotations

import sys

from roboloc.cli import main

if __name__ == "__main__":  # pragma: no cover - a process entry point
    sys.exit(main(["ros1", *sys.argv[1:]]))
