"""The `rhino` command line: up, down, status, simulate, and every module's tools.

Each sub-command lives in compose/commands/<name>.py with `register(subparsers)`; they are found
automatically, so a module adds its tools without editing this file.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys

from compose import commands


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="rhino", description="RHINO, the museum tour-guide robot")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for info in sorted(pkgutil.iter_modules(commands.__path__), key=lambda m: m.name):
        try:
            mod = importlib.import_module(f"compose.commands.{info.name}")
            mod.register(sub)
        except Exception as e:  # one broken tool must not take `rhino up` / `rhino down` with it
            print(f"rhino: the '{info.name}' command is unavailable: {type(e).__name__}: {e}", file=sys.stderr)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
