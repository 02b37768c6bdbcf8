"""``stereoloc <command>``: the dispatcher.

Each subcommand lives in ``stereoloc/cli/<name>.py`` and provides::

    HELP = "one line for the command list"
    def add_parser(subparsers) -> argparse.ArgumentParser   # registers its arguments
    def run(args) -> int                                     # does the work; 0 ok, 1 partial

Modules import only the standard library at top level, so ``--help`` is instant; heavy
imports go inside ``run``. A :class:`~stereoloc.errors.StereolocError` becomes one line on
stderr and exit code 2.
"""
from __future__ import annotations

import argparse
import importlib
import importlib.util
import sys

#: Subcommands in the order the data flows; a module that does not exist yet is skipped.
COMMANDS = ("rig", "board", "sim", "extract", "calibrate", "locate", "detect", "evaldet", "report",
            "navline", "map", "demo")


def _modules():
    for name in COMMANDS:
        modname = f"stereoloc.cli.{name.replace('-', '_')}"
        if importlib.util.find_spec(modname) is not None:
            yield name, importlib.import_module(modname)


def build_parser() -> argparse.ArgumentParser:
    from .. import __version__

    parser = argparse.ArgumentParser(
        prog="stereoloc",
        description="Locate orchard tree trunks with a calibrated stereo camera.",
        epilog="Example: stereoloc demo -o demo-out    (run 'stereoloc COMMAND --help' for each command)",
    )
    parser.add_argument("--version", action="version", version=f"stereoloc {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, mod in _modules():
        p = mod.add_parser(sub)
        p.set_defaults(_run=mod.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "_run", None):
        parser.print_help()
        return 2
    from ..errors import StereolocError, os_error_text

    try:
        return int(args._run(args) or 0)
    except StereolocError as e:
        print(f"stereoloc: error: {e}", file=sys.stderr)
        return 2
    except OSError as e:
        # a file or folder the OS refused (outside the atomic writers): still one line naming it
        where = e.filename if e.filename is not None else "output"
        why = ("a file of that name is in the way of a folder" if isinstance(e, FileExistsError)
               else os_error_text(e))
        print(f"stereoloc: error: {where}: {why}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("stereoloc: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
