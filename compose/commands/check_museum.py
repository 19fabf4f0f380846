"""rhino check-museum FILE: what cannot work in a museum file, before anything starts (issue 18).

Errors (exit code 1) and warnings, each with the item, the reason and where; `--json` prints one object.
`rhino up` runs the same check first (`refuse_bad_museum`) and stops on an error with that one message,
instead of starting services that would fail on the museum and be restarted forever.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import TextIO


def check(name_or_path: str, resolution: float | None = None, margin: float | None = None
          ) -> tuple[str, list]:
    """(the file's name, its problems) for a museum name (sim/museums) or path."""
    from shared.museum import MuseumError, museum_path
    from shared.museum.checks import MARGIN, PLAN_RESOLUTION, Problem, check_file

    try:
        path = museum_path(name_or_path)
    except MuseumError as exc:
        return str(name_or_path), [Problem("error", "unknown_museum", "museum", "a museum name or file",
                                           str(exc).split("got ", 1)[-1])]
    _, problems = check_file(path, PLAN_RESOLUTION if resolution is None else resolution,
                             margin=MARGIN if margin is None else margin)
    return path.name, problems


def refuse_bad_museum(name_or_path: str, stream: TextIO | None = None) -> bool:
    """Check a museum before a deployment starts: print its problems; True when it has an error (refuse)."""
    from shared.museum.checks import errors, format_problems

    stream = stream or sys.stderr
    name, problems = check(name_or_path)
    if problems:
        print(format_problems(name, problems), file=stream)
    if errors(problems):
        print(f"rhino: not starting: the museum {name} has errors (`rhino check-museum {name_or_path}` lists "
              "them; fix the file and start again)", file=stream)
        return True
    return False


def _run(args: argparse.Namespace) -> int:
    from shared.museum.checks import errors, format_problems

    worst = 0
    report = []
    for f in args.files:
        name, problems = check(f, args.resolution, args.margin)
        report.append({"file": name, "ok": not errors(problems), "errors": len(errors(problems)),
                       "warnings": len(problems) - len(errors(problems)),
                       "problems": [p.as_dict() for p in problems]})
        if not args.json:
            print(format_problems(name, problems))
        if errors(problems):
            worst = 1
    if args.json:
        print(json.dumps(report[0] if len(report) == 1 else report, indent=None))
    return worst


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("check-museum", help="check museum files: errors and warnings with the item, reason "
                       "and where (exit 1 on errors)")
    p.add_argument("files", nargs="+", metavar="FILE", help="museum files (or names in sim/museums)")
    p.add_argument("--json", action="store_true", help="one JSON object (a list for several files)")
    p.add_argument("--resolution", type=float, default=None, help="planner grid, m (default 0.15)")
    p.add_argument("--margin", type=float, default=None,
                   help="m beyond the robot's radius a pose and a passage must keep (default 0.06, colli's)")
    p.set_defaults(func=_run)
