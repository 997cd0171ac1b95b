"""Build the ROS 2 interfaces that have no wheel: tf2_msgs, geographic_msgs, robot_localization.

Jazzy's wheels on PyPI carry the rosidl generators, their templates, the C headers and the
shared libraries of every interface package they ship, but no ``tf2_msgs`` (``/tf``) and no
robot_localization services.  This module runs the same generators that ``colcon build`` runs
(through ``rosidl_generate_interfaces``) on the definitions in ``interfaces/`` and compiles their
output with the system's C and C++ compilers, without CMake or ament:

1. ``.msg``/``.srv`` -> ``.idl`` (rosidl_adapter);
2. the type description and its RIHS01 hash (rosidl_generator_type_description), from the
   dependencies' descriptions under ``share/``, so a type's hash is the one every ROS 2 Jazzy
   installation computes for it;
3. the C structures, the introspection and Fast CDR type supports, the type-support dispatcher
   and the Python bindings (rosidl_generator_c, rosidl_typesupport_introspection_c,
   rosidl_typesupport_fastrtps_c, rosidl_typesupport_c, rosidl_generator_py);
4. one shared library per generator in ``PREFIX/lib`` (where the wheels' libraries are, so the
   type-support dispatcher finds them by name), the headers in ``PREFIX/include/<package>``, the
   definitions and descriptions in ``PREFIX/share/<package>`` and the Python package in the
   interpreter's ``site-packages``.

Run it with the interpreter that has the wheels (``make setup-ros2`` does)::

    .venv-ros2/bin/python -m roboloc.ros2.build_interfaces

Users with a ROS 2 distribution have these packages (``ros-jazzy-tf2-msgs``,
``ros-jazzy-geographic-msgs``, ``ros-jazzy-robot-localization``) and need none of this.
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import shutil
import subprocess
import sys
import sysconfig
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from roboloc.errors import ConfigError

__all__ = ["PACKAGES", "InterfacePackage", "build_package", "main"]

SOURCES = Path(__file__).resolve().parent / "interfaces"
TYPESUPPORTS = ("rosidl_typesupport_fastrtps_c", "rosidl_typesupport_introspection_c")


@dataclass(frozen=True)
class InterfacePackage:
    """One interface package: its name and the packages its types use."""

    name: str
    depends: tuple[str, ...]


# in build order: each package's dependencies come before it
PACKAGES = (
    InterfacePackage("tf2_msgs", ("geometry_msgs", "std_msgs", "builtin_interfaces")),
    InterfacePackage("geographic_msgs", ("geometry_msgs", "std_msgs", "builtin_interfaces")),
    InterfacePackage(
        "robot_localization",
        (
            "geographic_msgs",
            "geometry_msgs",
            "std_msgs",
            "builtin_interfaces",
            "service_msgs",
        ),
    ),
)


def _module(name: str) -> Any:
    return importlib.import_module(name)


def _interface_files(package: str) -> list[Path]:
    root = SOURCES / package
    return sorted(p.relative_to(root) for p in root.glob("*/*") if p.suffix in (".msg", ".srv"))


def _write_args(path: Path, args: dict[str, Any]) -> Path:
    path.write_text(json.dumps(args, indent=2), encoding="utf-8")
    return path


def _configure_visibility(template: Path, target: Path, package: str) -> None:
    text = template.read_text(encoding="utf-8")
    text = text.replace("@PROJECT_NAME_UPPER@", package.upper()).replace("@PROJECT_NAME@", package)
    target.parent.mkdir(parents=True, exist_ok=True)
    target.write_text(text, encoding="utf-8")


def _run(command: Sequence[str]) -> None:
    done = subprocess.run(list(command), capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise ConfigError(
            f"The interface build step must succeed. Got exit code {done.returncode} from "
            f"{' '.join(command[:3])} ...:\n{done.stderr[-4000:]}"
        )


@dataclass(frozen=True)
class _Toolchain:
    prefix: Path
    work: Path
    cc: str
    cxx: str

    @property
    def lib(self) -> Path:
        return self.prefix / "lib"

    def includes(self) -> list[str]:
        dirs = [self.work / "gen" / kind for kind in _GENERATED_KINDS]
        # each package's headers are under include/<package>/<package>/, Fast CDR's and Fast
        # DDS's directly under include/
        dirs.append(self.prefix / "include")
        dirs += sorted(p for p in (self.prefix / "include").iterdir() if p.is_dir())
        dirs.append(Path(sysconfig.get_paths()["include"]))
        dirs.append(Path(_module("numpy").get_include()))
        return [f"-I{d}" for d in dirs]

    def link(
        self, sources: Sequence[Path], target: Path, libraries: Sequence[str], *, cpp: bool
    ) -> None:
        """Compile ``sources`` into the shared library ``target``."""
        if not sources:
            return
        have = [name for name in libraries if (self.lib / f"lib{name}.so").exists()]
        compiler = self.cxx if cpp else self.cc
        flags = ["-std=c++17"] if cpp else ["-std=c11"]
        _run(
            [
                compiler,
                *flags,
                "-shared",
                "-fPIC",
                "-O2",
                "-w",
                *self.includes(),
                *[str(s) for s in sources],
                "-o",
                str(target),
                f"-L{self.lib}",
                f"-Wl,-rpath,{self.lib}",
                *[f"-l{name}" for name in have],
            ]
        )


_GENERATED_KINDS = ("c", "introspection_c", "fastrtps_c", "typesupport_c")


def _generate(package: InterfacePackage, tools: _Toolchain) -> dict[str, Path]:
    """Run the generators for ``package``; the output directory of each."""
    name = package.name
    share = tools.prefix / "share"
    stage = tools.work / "stage" / name
    idl_dir = tools.work / "idl" / name
    for path in (stage, idl_dir):
        shutil.rmtree(path, ignore_errors=True)
    shutil.copytree(SOURCES / name, stage)
    adapter_msg = _module("rosidl_adapter.msg")
    adapter_srv = _module("rosidl_adapter.srv")
    idl_tuples = []
    for rel in _interface_files(name):
        out = idl_dir / rel.parent
        out.mkdir(parents=True, exist_ok=True)
        convert = adapter_msg.convert_msg_to_idl if rel.suffix == ".msg" else None
        if convert is None:
            convert = adapter_srv.convert_srv_to_idl
        convert(stage, name, rel, out)
        idl_tuples.append(f"{idl_dir}:{rel.with_suffix('.idl')}")
    outputs = {kind: tools.work / "gen" / kind / name for kind in (*_GENERATED_KINDS, "py", "json")}
    for out in outputs.values():
        shutil.rmtree(out, ignore_errors=True)
        out.mkdir(parents=True)
    includes = [f"{dep}:{share / dep}" for dep in package.depends]
    args_dir = tools.work / "args" / name
    args_dir.mkdir(parents=True, exist_ok=True)
    hashed = _module("rosidl_generator_type_description").generate_type_hash(
        str(
            _write_args(
                args_dir / "type_description.json",
                {
                    "package_name": name,
                    "output_dir": str(outputs["json"]),
                    "idl_tuples": idl_tuples,
                    "include_paths": includes,
                },
            )
        )
    )
    descriptions = []
    for json_path in hashed:
        rel = Path(json_path).relative_to(outputs["json"]).with_suffix(".idl")
        descriptions.append(f"{rel}:{json_path}")
    interface_files = [str(stage / rel) for rel in _interface_files(name)]

    def args_for(kind: str, template_package: str) -> str:
        return str(
            _write_args(
                args_dir / f"{kind}.json",
                {
                    "package_name": name,
                    "output_dir": str(outputs[kind]),
                    "template_dir": str(share / template_package / "resource"),
                    "idl_tuples": idl_tuples,
                    "ros_interface_dependencies": [],
                    "ros_interface_files": interface_files,
                    "target_dependencies": [],
                    "type_description_tuples": descriptions,
                },
            )
        )

    _module("rosidl_generator_c").generate_c(args_for("c", "rosidl_generator_c"))
    _module("rosidl_typesupport_introspection_c").generate_c(
        args_for("introspection_c", "rosidl_typesupport_introspection_c")
    )
    _module("rosidl_typesupport_fastrtps_c").generate_typesupport_fastrtps_c(
        args_for("fastrtps_c", "rosidl_typesupport_fastrtps_c")
    )
    _module("rosidl_typesupport_c").generate_c(
        args_for("typesupport_c", "rosidl_typesupport_c"), list(TYPESUPPORTS)
    )
    _module("rosidl_generator_py.generate_py_impl").generate_py(
        args_for("py", "rosidl_generator_py"), ["rosidl_typesupport_c"]
    )
    for kind, template in (
        ("c", "rosidl_generator_c"),
        ("introspection_c", "rosidl_typesupport_introspection_c"),
        ("fastrtps_c", "rosidl_typesupport_fastrtps_c"),
    ):
        _configure_visibility(
            share / template / "resource" / f"{template}__visibility_control.h.in",
            outputs[kind] / "msg" / f"{template}__visibility_control.h",
            name,
        )
    return outputs


def _compile(package: InterfacePackage, outputs: dict[str, Path], tools: _Toolchain) -> None:
    name = package.name
    lib = tools.lib
    deps = package.depends

    def sources(kind: str, pattern: str) -> list[Path]:
        return sorted(outputs[kind].glob(pattern))

    generator_c = f"{name}__rosidl_generator_c"
    tools.link(
        sources("c", "*/detail/*.c"),
        lib / f"lib{generator_c}.so",
        ["rosidl_runtime_c", "rcutils", *[f"{d}__rosidl_generator_c" for d in deps]],
        cpp=False,
    )
    tools.link(
        sources("introspection_c", "*/detail/*.c"),
        lib / f"lib{name}__rosidl_typesupport_introspection_c.so",
        [
            generator_c,
            "rosidl_typesupport_introspection_c",
            "rosidl_runtime_c",
            "rcutils",
            *[f"{d}__rosidl_typesupport_introspection_c" for d in deps],
        ],
        cpp=False,
    )
    tools.link(
        sources("fastrtps_c", "*/detail/*.cpp"),
        lib / f"lib{name}__rosidl_typesupport_fastrtps_c.so",
        [
            generator_c,
            "rosidl_typesupport_fastrtps_c",
            "rosidl_typesupport_fastrtps_cpp",
            "rosidl_runtime_c",
            "rmw",
            "fastcdr",
            "rcutils",
            *[f"{d}__rosidl_typesupport_fastrtps_c" for d in deps],
            *[f"{d}__rosidl_generator_c" for d in deps],
        ],
        cpp=True,
    )
    typesupport_c = f"{name}__rosidl_typesupport_c"
    tools.link(
        sources("typesupport_c", "*/*.cpp"),
        lib / f"lib{typesupport_c}.so",
        [
            generator_c,
            "rosidl_typesupport_c",
            "rosidl_runtime_c",
            "rcpputils",
            "rcutils",
            *[f"{d}__rosidl_typesupport_c" for d in deps],
        ],
        cpp=True,
    )
    generator_py = f"{name}__rosidl_generator_py"
    tools.link(
        sources("py", "*/_*_s.c"),
        lib / f"lib{generator_py}.so",
        [
            generator_c,
            typesupport_c,
            "rosidl_runtime_c",
            "rcutils",
            *[f"{d}__rosidl_generator_py" for d in deps],
            *[f"{d}__rosidl_generator_c" for d in deps],
        ],
        cpp=False,
    )
    site = Path(sysconfig.get_paths()["purelib"]) / name
    shutil.rmtree(site, ignore_errors=True)
    shutil.copytree(outputs["py"], site, ignore=shutil.ignore_patterns("*.c"))
    (site / "__init__.py").touch()
    tools.link(
        sorted(outputs["py"].glob("_*_s.ep.rosidl_typesupport_c.c")),
        site / f"{name}_s__rosidl_typesupport_c{sysconfig.get_config_var('EXT_SUFFIX')}",
        [generator_py, typesupport_c, generator_c, "rosidl_runtime_c", "rcutils"],
        cpp=False,
    )


def _install_data(package: InterfacePackage, outputs: dict[str, Path], tools: _Toolchain) -> None:
    name = package.name
    share = tools.prefix / "share" / name
    shutil.rmtree(share, ignore_errors=True)
    shutil.copytree(SOURCES / name, share)
    for path in (tools.work / "idl" / name).rglob("*.idl"):
        shutil.copy2(path, share / path.parent.name / path.name)
    for path in outputs["json"].rglob("*.json"):
        shutil.copy2(path, share / path.parent.name / path.name)
    index = tools.prefix / "share" / "ament_index" / "resource_index" / "packages"
    index.mkdir(parents=True, exist_ok=True)
    (index / name).touch()
    include = tools.prefix / "include" / name / name
    shutil.rmtree(include.parent, ignore_errors=True)
    for kind in _GENERATED_KINDS:
        for header in outputs[kind].rglob("*.h"):
            target = include / header.relative_to(outputs[kind])
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(header, target)


def build_package(package: InterfacePackage, *, prefix: Path, work: Path) -> None:
    """Generate, compile and install one interface package into ``prefix``."""
    tools = _Toolchain(
        prefix=prefix,
        work=work,
        cc=os.environ.get("CC", "cc"),
        cxx=os.environ.get("CXX", "c++"),
    )
    outputs = _generate(package, tools)
    _compile(package, outputs, tools)
    _install_data(package, outputs, tools)


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m roboloc.ros2.build_interfaces [--prefix DIR] [--work DIR]``."""
    parser = argparse.ArgumentParser(prog="python -m roboloc.ros2.build_interfaces")
    parser.add_argument("--prefix", type=Path, default=Path(sys.prefix))
    parser.add_argument("--work", type=Path, default=Path(sys.prefix) / "build-interfaces")
    parser.add_argument("packages", nargs="*", help="only these packages (default: all)")
    args = parser.parse_args(argv)
    wanted = set(args.packages) or {p.name for p in PACKAGES}
    unknown = wanted - {p.name for p in PACKAGES}
    if unknown:
        names = ", ".join(p.name for p in PACKAGES)
        raise ConfigError(f"The 'packages' argument must name {names}. Got {sorted(unknown)}.")
    for package in PACKAGES:
        if package.name in wanted:
            build_package(package, prefix=args.prefix.resolve(), work=args.work.resolve())
            print(f"built {package.name}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
