"""``hiball smooth RECORDING.mcap --out smoothed.tum [--leds FILE] [--json]``: the best
trajectory a recorded session's readings allow: the survey's batch solver with every LED held
(at the recording's final LED database, or ``--leds``), written as a TUM file at the recorded
estimates' times, with the identity header ``hiball simulate --out`` writes. Where the
recording's simulated lab can be rebuilt, ``--json`` also scores the smoothed trajectory and
the recorded SCAAT estimates against its truth on the same readings."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

import numpy as np

from .. import batch, motion
from .._hiball import seal_text
from ..fileio import check_output_set, write_text_atomic
from ._checks import input_file, interruptible, output_file
from .simulate import TUM_HEADER, positive_float



def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "smooth",
        help="the best trajectory a recording's readings allow (batch, LEDs held)",
        description=(
            "Smooth a recorded session (hiball simulate --record or hiball serve --record): every reading at once, the "
            "LEDs held at the recording's final LED database (or --leds), solved for the ball's continuous-time "
            "trajectory with the tracker's own motion model and a robust loss. Writes a TUM file at the recorded "
            "estimates' times. Refuses when the readings do not fit (e.g. a map that is not this ceiling's)."
        ),
    )
    p.add_argument("recording", type=input_file, metavar="RECORDING.mcap", help="the recording")
    p.add_argument("--out", type=output_file, required=True, metavar="FILE.tum", help="the smoothed trajectory to write")
    p.add_argument("--leds", type=input_file, default=None, metavar="FILE", help="hold the LEDs at this LED database (hiball survey --out, or simulate --out DIR/leds.json) instead of the recording's final one")
    p.add_argument("--ball", type=int, default=0, metavar="N", help="the ball to write (default 0)")
    p.add_argument("--knot-rate-hz", type=positive_float, default=None, metavar="HZ", help=f"trajectory knots per second (default: the solver's, {batch.batch_options_default('smooth')['knot_rate_hz']:g})")
    p.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from .simulate import jsonable

    if args.leds:
        check_output_set(args.leds)
    options: dict[str, Any] = {}
    if args.knot_rate_hz is not None:
        options["knot_rate_hz"] = float(args.knot_rate_hz)
    result = interruptible(batch.smooth, args.recording, leds=args.leds, ball=args.ball, options=options or None, progress=not args.quiet)
    fit = result["fit"]
    if not fit["readings_fit"]:
        raise ValueError(f"{args.recording}: the smoothed trajectory was not written to {args.out}: {fit['reason']}")
    if not fit["passed"]:
        print(f"hiball smooth: warning: {fit['reason']}; those LEDs' readings weigh less (robust loss) or are dropped", file=sys.stderr)
    ident = result["identity"]
    header = TUM_HEADER + (f"# identity: {json.dumps(ident, sort_keys=True)}\n" if ident is not None else "")
    traj = motion.Trajectory(np.asarray(result["t_s"], float), np.asarray(result["position_m"], float), np.asarray(result["quat_xyzw"], float))
    write_text_atomic(args.out, seal_text(header + motion.format_tum(traj)))
    s: dict[str, Any] = {
        "recording": args.recording,
        "out": args.out,
        "estimates": int(len(result["t_s"])),
        "readings": int(result["readings"]),
        "readings_outliers": int(fit["readings_outliers"]),
        "chi2_per_dof": fit["chi2_per_dof"],
        "bad_leds": len(fit["bad_leds"]),
        "iterations": len(result["iterations"]),
        "wall_seconds": float(result["wall_seconds"]),
        "truth": False,
    }
    the_lab = batch.recorded_lab(result["notes"])
    if the_lab is not None:
        s.update(batch.smooth_scores(result, the_lab, ball=args.ball))
        s["truth"] = True
    else:
        s["position_rmse_mm"] = None
        s["orientation_rmse_deg"] = None
    s = dict(jsonable(s))
    if args.json:
        print(json.dumps(s, allow_nan=False))
    else:
        rows = [
            ("recording", s["recording"]),
            ("readings", f"{s['readings']} used ({s['readings_outliers']} dropped as gross); chi2/dof {s['chi2_per_dof']:.3f}"),
        ]
        if s["truth"]:
            rows += [
                ("batch", f"position RMSE {s['position_rmse_mm']:.4f} mm, orientation RMSE {s['orientation_rmse_deg']:.5f} deg"),
                ("SCAAT", f"position RMSE {s['scaat_position_rmse_mm']:.4f} mm, orientation RMSE {s['scaat_orientation_rmse_deg']:.5f} deg"),
                ("SCAAT / batch", f"position {s['scaat_over_batch_position']:.3f}, orientation {s['scaat_over_batch_orientation']:.3f}"),
            ]
        rows += [("wall time", f"{s['wall_seconds']:.1f} s"), ("wrote", f"{s['out']} ({s['estimates']} poses)")]
        w = max(len(k) for k, _ in rows)
        print("\n".join(f"{k:<{w}}  {v}" for k, v in rows))
    sys.stdout.flush()
    return 0
