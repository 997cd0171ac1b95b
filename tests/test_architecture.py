"""What may import what (docs/architecture.md): every ``import roboloc...`` in src, checked.

The imports are read from the source (including those inside functions), so a lazy import
cannot slip past.  Each layer lists the other layers -- or, where only part of one is meant,
the modules -- it may import; its own modules are always allowed.
"""

from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

import pytest

import roboloc

SRC = Path(roboloc.__file__).resolve().parent

_FOUNDATION = ("roboloc.errors",)
_PEER = "roboloc.peer"
_BASE = (
    *_FOUNDATION,
    _PEER,
    "roboloc.core",
    "roboloc.frames",
    "roboloc.geo",
    "roboloc.diagnostics",
)
_RECORDS = "roboloc.sensing.messages"

#: layer -> what it may import besides itself (module names or package prefixes).
ALLOWED: dict[str, tuple[str, ...]] = {
    "roboloc.errors": (),
    "roboloc.diagnostics": (),
    "roboloc.peer": (),
    "roboloc.core": _FOUNDATION,
    "roboloc.geo": _FOUNDATION,
    "roboloc.frames": (*_FOUNDATION, _PEER, "roboloc.core.state", "roboloc.core.layout"),
    "roboloc.msg": (),
    "roboloc.config": (*_BASE,),
    "roboloc.sensing": (*_BASE, "roboloc.config"),
    "roboloc.io": (*_BASE, "roboloc.msg", _RECORDS),
    "roboloc.localize": (*_BASE, "roboloc.config", "roboloc.sensing", "roboloc.io"),
    "roboloc.eval": (*_BASE, "roboloc.io", _RECORDS),
    "roboloc.sim": (*_BASE, "roboloc.io", _RECORDS),
    "roboloc.datasets": (*_BASE, "roboloc.config", "roboloc.io", _RECORDS),
    "roboloc.navsat_plot": (*_BASE, "roboloc.localize", _RECORDS),
    "roboloc.view": (*_BASE, "roboloc.io", _RECORDS),
    "roboloc.report": (
        "roboloc", *_BASE, "roboloc.config", "roboloc.sensing", "roboloc.io",
        "roboloc.localize", "roboloc.eval", "roboloc.sim",
    ),
    "roboloc.fleet": (
        "roboloc", *_BASE, "roboloc.config", "roboloc.io", "roboloc.localize", "roboloc.eval",
        "roboloc.report",
    ),
    "roboloc.ros1": (
        *_BASE, "roboloc.config", "roboloc.sensing", "roboloc.io", "roboloc.localize",
        "roboloc.view",
    ),
    "roboloc.ros2": (*_BASE, "roboloc.config", "roboloc.sensing", "roboloc.io", "roboloc.localize"),
    "roboloc.commands": (
        "roboloc", *_BASE, "roboloc.config", "roboloc.sensing", "roboloc.io", "roboloc.localize",
        "roboloc.eval", "roboloc.sim", "roboloc.datasets", "roboloc.report", "roboloc.ros1",
        "roboloc.ros2", "roboloc.navsat_plot", "roboloc.view", "roboloc.fleet",
    ),
    "roboloc.cli": ("roboloc", *_FOUNDATION, "roboloc.commands"),
}  # fmt: skip

#: Entry points that may start the command line.
ENTRY_POINTS = {"roboloc.ros1.__main__": ("roboloc.cli",)}


def _module_name(path: Path) -> str:
    parts = path.relative_to(SRC.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _layer(module: str) -> str:
    parts = module.split(".")
    return ".".join(parts[:2]) if len(parts) > 1 else module


def _imports(path: Path) -> set[str]:
    """Every roboloc module ``path`` imports, relative imports resolved."""
    module = _module_name(path)
    package = module.split(".") if path.name == "__init__.py" else module.split(".")[:-1]
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - node.level + 1]
                name = ".".join([*base, *([node.module] if node.module else [])])
            else:
                name = node.module or ""
            found.add(name)
            # "from roboloc import datasets" imports a module, not just the package
            found.update(
                f"{name}.{alias.name}"
                for alias in node.names
                if (SRC.parent / name.replace(".", "/") / alias.name).is_dir()
                or (SRC.parent / name.replace(".", "/") / f"{alias.name}.py").is_file()
            )
    return {name for name in found if name == "roboloc" or name.startswith("roboloc.")}


def _matches(name: str, prefixes: tuple[str, ...]) -> bool:
    return any(name == p or name.startswith(p + ".") for p in prefixes)


def _violations(layer: str) -> list[str]:
    out = []
    allowed = ALLOWED[layer]
    for path in sorted(SRC.rglob("*.py")):
        module = _module_name(path)
        if _layer(module) != layer:
            continue
        extra = ENTRY_POINTS.get(module, ())
        for name in sorted(_imports(path)):
            if name == "roboloc" and "roboloc" not in allowed:
                out.append(f"{module} imports the package root")
            elif name != "roboloc" and _layer(name) == layer:
                continue
            elif name != "roboloc" and not _matches(name, allowed + extra):
                out.append(f"{module} imports {name}")
    return out


def test_every_module_belongs_to_a_listed_layer() -> None:
    layers = {_layer(_module_name(p)) for p in SRC.rglob("*.py")} - {"roboloc"}
    assert layers - set(ALLOWED) == set()


@pytest.mark.parametrize("layer", sorted(ALLOWED))
def test_layer_imports_only_what_it_may(layer: str) -> None:
    assert _violations(layer) == []


def test_the_core_imports_no_other_layer() -> None:
    core = [p for p in SRC.rglob("*.py") if _layer(_module_name(p)) == "roboloc.core"]
    imported = {_layer(name) for p in core for name in _imports(p)}
    assert imported <= {"roboloc.core", "roboloc.errors"}


def test_sensing_imports_no_localize_ros1_or_commands() -> None:
    sensing = [p for p in SRC.rglob("*.py") if _layer(_module_name(p)) == "roboloc.sensing"]
    imported = {_layer(name) for p in sensing for name in _imports(p)}
    assert imported.isdisjoint({"roboloc.localize", "roboloc.ros1", "roboloc.commands"})
    assert "roboloc.config" in imported  # the check sees real imports


def test_a_forbidden_import_is_reported(monkeypatch: pytest.MonkeyPatch) -> None:
    """The check can fail, and relative imports are resolved (``from ._frames import``)."""
    assert "roboloc.ros1._frames" in _imports(SRC / "ros1" / "node.py")
    assert _imports(SRC / "report" / "html.py") == {"roboloc"}
    monkeypatch.setitem(ALLOWED, "roboloc.io", ("roboloc.errors", "roboloc.frames"))
    found = _violations("roboloc.io")
    assert "roboloc.io.writers imports roboloc.sensing.messages" in found
    assert _matches("roboloc.sensing.sensors", (_RECORDS,)) is False


#: What a command line that only parses its arguments must not import (roboloc --help, a
#: misspelt option): the numerical stack and the log readers, which take most of a second
_HEAVY = ("numpy", "numba", "scipy", "rosbags", "matplotlib", "yaml")


def _imported_after(code: str) -> set[str]:
    """The heavy top-level packages in ``sys.modules`` after a fresh interpreter runs ``code``."""
    check = f"{code}\nimport sys\nprint(' '.join(sorted({{m.split('.')[0] for m in sys.modules}})))"
    env = {**os.environ, "PYTHONPATH": str(SRC.parent)}
    done = subprocess.run([sys.executable, "-c", check], capture_output=True, text=True,
                          env=env, check=True, timeout=120)  # fmt: skip
    return set(done.stdout.split()) & set(_HEAVY)


def test_the_command_line_parser_imports_no_numerical_package() -> None:
    """``import roboloc.cli`` and building its whole argument tree import none of
    :data:`_HEAVY`; each command imports them when it runs."""
    assert _imported_after("import roboloc.cli") == set()
    assert _imported_after("import roboloc.cli\nroboloc.cli._parser()") == set()
    # the check sees a real import
    assert _imported_after("import roboloc.commands.run\nimport roboloc.localize.runner") >= {
        "numpy", "numba"
    }  # fmt: skip


def test_the_smooth_command_offers_the_smoothers_there_are() -> None:
    from roboloc.commands.smooth import METHODS
    from roboloc.localize.smooth import SMOOTHING_METHODS

    assert METHODS == SMOOTHING_METHODS
