"""The ``uav-twin`` command line.  Each verb lives in ``uav_twin/commands/<verb>.py``.

Every verb exits 2 on bad input with one line naming the problem and the fix (no traceback).
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from uav_twin import __version__

# Order is the order of ``uav-twin --help``.
VERBS = (
    "run",
    "plan",
    "size",
    "train",
    "p2",
    "twin",
    "sitl",
    "netem",
    "sweep",
    "export",
    "replay",
    "layout",
    "evaluate",
    "scenario",
    "calibrate",
)


class _Formatter(argparse.HelpFormatter):
    """argparse's formatter, with every option's default shown where its help does not say it."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        if shows_default(action) and "default" not in text:
            text += " (default: %(default)s)"
        return text


def shows_default(action: argparse.Action) -> bool:
    """Whether ``action`` has a default worth printing (not a flag's False, not None, not empty)."""
    if action.nargs == 0 or action.default in (None, argparse.SUPPRESS) or action.default == []:
        return False
    return not isinstance(action, argparse._HelpAction | argparse._VersionAction)


class _Parser(argparse.ArgumentParser):
    def __init__(self, *args, **kwargs) -> None:
        kwargs.setdefault("formatter_class", _Formatter)
        super().__init__(*args, **kwargs)

    def error(self, message: str) -> None:  # one line, exit 2 (argparse's own code)
        self.exit(2, f"uav-twin: error: {message} (see '{self.prog} --help')\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="uav-twin",
        description="Digital twin and mission executor for solar-powered UAV base-station fleets.",
    )
    parser.add_argument("--version", action="version", version=f"uav-twin {__version__}")
    sub = parser.add_subparsers(dest="verb", metavar="VERB", parser_class=_Parser)
    for verb in VERBS:
        importlib.import_module(f"uav_twin.commands.{verb}").register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    from uav_twin.twin.model.errors import UavTwinError

    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except UavTwinError as err:  # bad input: 2; a link or vehicle that failed: its own status (3)
        print(f"uav-twin {args.verb}: error: {err}", file=sys.stderr)
        return int(getattr(err, "exit_code", 2))
    except KeyboardInterrupt:
        print(f"uav-twin {args.verb}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
