"""``hiball survey RECORDING.mcap --out leds.json [--reference FILE] [--json]``: the ceiling
survey, a batch bundle adjustment of every LED position together with the ball's trajectory
from every reading of a recorded session (``hiball::batch``). The map is written only when the
readings fit it (the fit check); it carries each LED's marginal covariance and the recording's
identity, and is what ``hiball simulate --leds`` and ``hiball coupon --leds`` load."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from .. import batch
from ..fileio import write_text_atomic
from ._checks import input_file, interruptible, output_file
from .simulate import positive_float


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "survey",
        help="survey the ceiling from a recording: every LED position and the trajectory, in batch",
        description=(
            "Survey the ceiling from a recorded session (hiball simulate --record or hiball serve --record): a batch "
            "bundle adjustment of every LED read and the ball's continuous-time trajectory from every reading, "
            "robust to gross readings. The map's frame is fixed by a prior on every LED at its design position with "
            "the installation sigma (default) or by a few surveyed reference LEDs (--reference). The map is written "
            "with each LED's marginal covariance, and only when the readings fit it."
        ),
    )
    p.add_argument("recording", type=input_file, metavar="RECORDING.mcap", help="the recording")
    p.add_argument("--out", type=output_file, required=True, metavar="FILE.json", help="the surveyed LED database to write (hiball simulate --leds FILE)")
    p.add_argument(
        "--reference", type=input_file, default=None, metavar="FILE.json",
        help='fix the map by surveyed reference LEDs instead of the design prior: {"format": "hiball-reference-leds", "leds": [{"led": 0, "position_m": [x, y, z], "sigma_m": 1e-4}, ...]} (at least 3 read LEDs, not in a line)',
    )
    p.add_argument("--knot-rate-hz", type=positive_float, default=None, metavar="HZ", help=f"trajectory knots per second (default: the solver's, {batch.batch_options_default('survey')['knot_rate_hz']:g})")
    p.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    p.set_defaults(func=run)


def summary_of(result: dict[str, Any], recording: str) -> dict[str, Any]:
    """The figures of a survey (and, where the recording's lab can be rebuilt, against its truth)."""
    from .simulate import jsonable

    fit = result["fit"]
    out: dict[str, Any] = {
        "recording": recording,
        "readings": int(result["readings"]),
        "readings_outliers": int(fit["readings_outliers"]),
        "measurements": int(result["measurements"]),
        "leds_solved": int(sum(1 for n in result["led_readings"] if n > 0)),
        "unknowns": int(result["unknowns"]),
        "chi2_per_dof": fit["chi2_per_dof"],
        "fit_passed": bool(fit["passed"]),
        "fit_reason": fit["reason"],
        "bad_leds": fit["bad_leds"],
        "iterations": len(result["iterations"]),
        "wall_seconds": float(result["wall_seconds"]),
        "covariance_wall_seconds": float(result["covariance_wall_seconds"]),
        "truth": False,
    }
    the_lab = batch.recorded_lab(result["notes"])
    if the_lab is not None:
        out.update(batch.survey_scores(result, the_lab))
        out["truth"] = True
    else:
        for k in ("led_error_rms_mm_initial", "led_error_rms_mm_final", "frame_offset_mm", "frame_rotation_deg"):
            out[k] = None
    return dict(jsonable(out))


def run(args: argparse.Namespace) -> int:
    options: dict[str, Any] = {}
    if args.knot_rate_hz is not None:
        options["knot_rate_hz"] = float(args.knot_rate_hz)
    result = interruptible(batch.survey, args.recording, reference=args.reference, options=options or None, progress=not args.quiet)
    s = summary_of(result, args.recording)
    if not s["fit_passed"]:
        raise ValueError(f"{args.recording}: the surveyed map was not written to {args.out}: {s['fit_reason']}")
    write_text_atomic(args.out, result["led_database_json"])
    s["out"] = args.out
    if args.json:
        print(json.dumps(s, allow_nan=False))
    else:
        print(table(s))
    sys.stdout.flush()
    return 0


def _f(v: Any, nd: int = 3) -> str:
    return "n/a" if v is None else f"{v:.{nd}f}"


def table(s: dict[str, Any]) -> str:
    rows = [
        ("recording", s["recording"]),
        ("readings", f"{s['readings']} used ({s['readings_outliers']} dropped as gross), {s['leds_solved']} LEDs solved for, {s['unknowns']} unknowns"),
        ("fit", f"chi2/dof {_f(s['chi2_per_dof'])} (the readings' predicted noise gives 1)"),
    ]
    if s["truth"]:
        rows += [
            ("LED error RMS", f"design {_f(s['led_error_rms_mm_initial'])} mm -> survey {_f(s['led_error_rms_mm_final'])} mm (LEDs read >= {s['min_readings']} times)"),
            ("  all read", f"{_f(s['led_error_rms_mm_initial_all_measured'])} -> {_f(s['led_error_rms_mm_final_all_measured'])} mm"),
            ("  after rigid fit", f"{_f(s['led_error_rms_mm_initial_rigid'])} -> {_f(s['led_error_rms_mm_final_rigid'])} mm"),
            ("frame", f"offset {_f(s['frame_offset_mm'])} mm, rotation {_f(s['frame_rotation_deg'], 4)} deg"),
        ]
    rows += [("wall time", f"{_f(s['wall_seconds'], 1)} s (covariance {_f(s['covariance_wall_seconds'], 1)} s)"), ("wrote", s["out"])]
    w = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{w}}  {v}" for k, v in rows)
