"""rhino up / down / status: the supervisor's commands."""

from __future__ import annotations

import argparse
import json
import sys


def _up(args: argparse.Namespace) -> int:
    import os

    from compose.commands.check_museum import refuse_bad_museum
    from compose.supervisor import main_up
    from shared.config import ConfigError, Settings

    if args.museum:
        os.environ["RHINO_MUSEUM"] = args.museum          # every service reads RHINO_MUSEUM
    try:
        museum = Settings.from_env().museum
    except ConfigError as e:
        print(f"rhino: not starting: {e}", file=sys.stderr)
        return 2
    if refuse_bad_museum(museum):                         # one message, not a service restarted forever
        return 2
    only = [s for s in args.only.split(",") if s] if args.only else None
    return main_up(port_offset=args.port_offset, only=only, deployment=args.deployment)


def _down(args: argparse.Namespace) -> int:
    from compose.supervisor import down

    return down()


def _status(args: argparse.Namespace) -> int:
    from compose.supervisor import print_status, status

    st = status()
    if args.json:
        print(json.dumps(st))
    else:
        print_status(st)
    return 0 if st["running"] else 1


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("up", help="start Redis and every service of compose/museum.toml; Ctrl-C stops all")
    p.add_argument("--port-offset", type=int, default=0, help="add this to every service's port")
    p.add_argument("--only", default="", help="comma-separated services to start (with their dependencies)")
    p.add_argument("--deployment", default=None, help="deployment file (default compose/museum.toml)")
    p.add_argument("--museum", default=None, help="museum name or file (sets RHINO_MUSEUM; checked before start)")
    p.set_defaults(func=_up)
    p = sub.add_parser("down", help="stop everything `rhino up` started, Redis included")
    p.set_defaults(func=_down)
    p = sub.add_parser("status", help="health, pid, uptime and restarts of every service")
    p.add_argument("--json", action="store_true", help="one JSON object instead of a table")
    p.set_defaults(func=_status)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(1)
