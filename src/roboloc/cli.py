"""The ``roboloc`` command: parse arguments, run a subcommand, map errors to exit codes.

Exit codes: 0 success, 1 internal error, 2 bad configuration or arguments, 3 bad data.
Errors print one line; ``--debug`` shows the traceback.  The subcommands live in
:mod:`roboloc.commands`; each keeps its heavy imports inside its ``run``.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import os
import sys
from collections.abc import Sequence

from roboloc import __version__
from roboloc.commands import COMMANDS
from roboloc.errors import ConfigError, DataError, FrameError, RobolocError

__all__ = ["EXIT_CONFIG", "EXIT_DATA", "EXIT_INTERNAL", "EXIT_OK", "main"]

EXIT_OK = 0
EXIT_INTERNAL = 1
EXIT_CONFIG = 2
EXIT_DATA = 3


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="roboloc", description="Robot localization by Kalman-filter sensor fusion."
    )
    parser.add_argument("--version", action="version", version=f"roboloc {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    for name, module, help_text in COMMANDS:
        command = sub.add_parser(name, help=help_text)
        command.add_argument(
            "--debug", action="store_true", help="show tracebacks and debug logging"
        )
        getattr(_module(module), "add_arguments")(command)  # noqa: B009
        command.set_defaults(module=module)
    return parser


def _module(module: str) -> object:
    return importlib.import_module(f"roboloc.commands.{module}")


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the console script; returns the exit code."""
    parser = _parser()
    args, extra = parser.parse_known_args(argv)
    if extra:
        # ROS remappings (name:=value) may stand anywhere on a ROS command line
        take = getattr(_module(args.module), "take_extra_arguments", None)
        if take is None or not take(args, extra):
            parser.error(f"unrecognized arguments: {' '.join(extra)}")
    logging.basicConfig(
        level=logging.DEBUG if args.debug else logging.WARNING,
        format="roboloc: %(levelname)s: %(message)s",
    )
    try:
        code: int = getattr(_module(args.module), "run")(args)  # noqa: B009
        return code
    except ConfigError as err:
        if args.debug:
            raise
        print(f"roboloc: configuration error: {err}", file=sys.stderr)
        return EXIT_CONFIG
    except (DataError, FrameError) as err:
        if args.debug:
            raise
        print(f"roboloc: data error: {err}", file=sys.stderr)
        return EXIT_DATA
    except RobolocError as err:
        if args.debug:
            raise
        print(f"roboloc: error: {err}", file=sys.stderr)
        return EXIT_INTERNAL
    except BrokenPipeError:
        # the reader of the output went away (``roboloc eval ... | head``): stop quietly, and
        # keep Python from reporting the same broken pipe again when it flushes at exit
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
