"""rhino score-relations: the SLAM benchmark's metric (Kümmerle et al. 2009) of a track against relations."""

from __future__ import annotations

import argparse
import json
import math
import sys


def _run(args: argparse.Namespace) -> int:
    from shared.relations import TrackError, read_relations, read_track, score_relations

    if not (math.isfinite(args.tolerance) and args.tolerance > 0):
        print(f"rhino score-relations: --tolerance: expected a positive number of seconds, got {args.tolerance}",
              file=sys.stderr)
        return 2
    try:
        stamps, poses = read_track(args.track)
        relations = read_relations(args.relations)
    except FileNotFoundError as e:
        print(f"rhino score-relations: {e.filename}: no such file", file=sys.stderr)
        return 2
    except (OSError, UnicodeDecodeError, TrackError) as e:
        print(f"rhino score-relations: {e}", file=sys.stderr)
        return 2
    if len(relations) == 0:
        print(f"rhino score-relations: {args.relations}: no relations in the file", file=sys.stderr)
        return 2
    score = score_relations(stamps, poses, relations, args.tolerance)
    if args.json:
        print(json.dumps(score.as_dict(), allow_nan=False))
    else:
        print(f"relations scored: {score.n} of {len(relations)} ({score.skipped} without track poses within "
              f"{args.tolerance * 1000:g} ms of both stamps)")
        print(f"translational error: {score.trans_abs[0]:.4f} ± {score.trans_abs[1]:.4f} m "
              f"(squared {score.trans_sq[0]:.5f} ± {score.trans_sq[1]:.5f} m²)")
        print(f"rotational error:    {score.rot_abs[0]:.3f} ± {score.rot_abs[1]:.3f} deg "
              f"(squared {score.rot_sq[0]:.3f} ± {score.rot_sq[1]:.3f} deg²)")
    return 0 if score.n > 0 else 1


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("score-relations", help="Kümmerle SLAM-benchmark errors of a track against relations")
    p.add_argument("track", help="track file: 'stamp x y theta' per line (rhino localize-log writes one)")
    p.add_argument("relations", help="relations file: 't1 t2 x y z roll pitch yaw' per line")
    p.add_argument("--tolerance", type=float, default=0.005, help="s between a relation's stamp and a track pose")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=_run)
