"""The core is pure: it imports no I/O, ROS, config, plotting or CLI, and does no work at import.

Each module of :mod:`roboloc.core` is imported in a fresh interpreter after numpy and numba, so
that whatever else it brings in shows up as new entries of ``sys.modules``.
"""

from __future__ import annotations

import json
import pkgutil
import subprocess
import sys

import pytest

import roboloc.core

CORE_MODULES = sorted(f"roboloc.core.{m.name}" for m in pkgutil.iter_modules(roboloc.core.__path__))

#: What the core may bring in besides the standard library, numpy and numba.
ALLOWED_ROBOLOC = ("roboloc", "roboloc.errors", "roboloc.core")
#: Named so that a failure says what went wrong (all of them are also outside ALLOWED_*).
FORBIDDEN = (
    "roboloc.io", "roboloc.ros1", "roboloc.config", "roboloc.report", "roboloc.commands",
    "roboloc.cli", "roboloc.sensing", "roboloc.localize", "rosbags", "rospy", "matplotlib",
    "pyproj",
)  # fmt: skip

_PROBE = """
import json, sys, threading
import numpy, numba
from numba.core.registry import CPUDispatcher
before = set(sys.modules)
module = __import__(sys.argv[1], fromlist=["_"])
compiled = [
    name for name, value in vars(module).items()
    if isinstance(value, CPUDispatcher) and value.signatures
]
print(json.dumps({
    "added": sorted(set(sys.modules) - before),
    "compiled": compiled,
    "threads": threading.active_count(),
}))
"""


def _probe(module: str) -> dict[str, object]:
    done = subprocess.run(
        [sys.executable, "-c", _PROBE, module], capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 0, done.stderr
    result: dict[str, object] = json.loads(done.stdout)
    return result


def _allowed(name: str) -> bool:
    root = name.split(".")[0]
    if root in sys.stdlib_module_names or root in ("numpy", "numba", "llvmlite"):
        return True
    return name in ALLOWED_ROBOLOC or name.startswith("roboloc.core.")


def test_every_core_module_is_probed() -> None:
    assert "roboloc.core.state" in CORE_MODULES and "roboloc.core.ekf" in CORE_MODULES
    assert len(CORE_MODULES) >= 10


@pytest.mark.parametrize("module", CORE_MODULES)
def test_core_module_is_pure_and_does_no_work_at_import(module: str) -> None:
    result = _probe(module)
    added = result["added"]
    assert isinstance(added, list)
    assert module in added or module == "roboloc.core"
    forbidden = [m for m in added if m.startswith(FORBIDDEN)]
    assert forbidden == [], f"{module} imports {forbidden}"
    others = [m for m in added if not _allowed(m)]
    assert others == [], f"{module} imports {others} besides the standard library and numba"
    assert result["compiled"] == [], f"{module} compiles kernels at import: {result['compiled']}"
    assert result["threads"] == 1, f"{module} starts a thread at import"


def test_the_probe_sees_a_module_that_is_not_pure() -> None:
    """The check can fail: the sensor pipeline imports the configuration."""
    added = _probe("roboloc.sensing.sensors")["added"]
    assert isinstance(added, list)
    assert "roboloc.config" in added
    assert not all(_allowed(m) for m in added)
