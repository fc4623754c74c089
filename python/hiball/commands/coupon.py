"""``hiball coupon``: the probe's accuracy experiment on the Boeing coupon (paper §6.1.3).

    hiball coupon                          # the default session, a table
    hiball coupon --json --seed 2
    hiball coupon --contributions          # what limits it: map, pivot calibration, noise

A probe (a HiBall on a 0.18 m pencil, :mod:`hiball.probe`) is pivot-calibrated in one dimple of
the Boeing coupon on a table (27 holes; the centre one mounts the plate, the other 26 are
dimples), then its tip is placed in each of the 26 dimples in turn and the pose sampled
while the button is pressed; the tip positions (calibrated offset) are fitted rigidly to the ideal
holes. Reports ``mean_error_mm`` and ``max_error_mm`` (the paper: 0.5 mm mean), the pivot
calibration's residual and its tip offset error against the truth.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from .. import probe
from ._checks import input_file, load_layout
from .simulate import _fmt, jsonable, nonnegative_float, seed_int


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "coupon",
        help="the probe's accuracy experiment: pivot calibration and the Boeing coupon's 26 dimples (§6.1.3)",
        description="Track a probe session in the simulated lab (paper §6.1.3): pivot calibration of the "
        "tip offset, the tip placed in each of the Boeing coupon's 26 dimples in turn (its 27th hole, the "
        "centre one, mounts the plate), a least-squares 6-D fit of the tip positions to the ideal "
        "holes; mean and maximum tip error.",
    )
    p.add_argument("--seed", type=seed_int, default=1, metavar="N", help="seed of the lab, the session and the tracker (default: 1)")
    p.add_argument("--led-map", choices=probe.LED_MAPS, default="learned", help=f"where the tracker's LED map starts: learned by a {probe.WARMUP_S:g} s walk (the system in daily use; default) or the design positions")
    p.add_argument("--leds", type=input_file, default=None, metavar="FILE", help="start from this LED database (hiball simulate --out DIR: DIR/leds.json, same seed) instead")
    p.add_argument("--led-error-mm", type=nonnegative_float, default=None, metavar="X", help="true LED installation error per axis, mm (default: the lab's, 3 mm)")
    p.add_argument("--table-height-m", type=nonnegative_float, default=probe.TABLE_HEIGHT_M, metavar="M", help=f"height of the dimples above the floor, m (default: {probe.TABLE_HEIGHT_M:g})")
    p.add_argument("--hold-s", type=nonnegative_float, default=probe.PRESS_HOLD_S, metavar="S", help=f"how long each button press lasts; its estimates are averaged (default: {probe.PRESS_HOLD_S:g}; 0: one estimate)")
    p.add_argument("--contributions", action="store_true", help="also run the same session with the LEDs at their design positions and with a perfect map, and list what each part costs")
    p.add_argument("--layout", type=input_file, default=None, metavar="FILE.toml", help="ceiling layout file (default: the built-in UNC lab)")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    p.set_defaults(func=run)


def _pair(r: dict[str, Any]) -> str:
    return f"mean {_fmt(r['mean_error_mm'])} mm, max {_fmt(r['max_error_mm'])} mm"


def table(r: dict[str, Any]) -> str:
    """A human summary of :func:`hiball.probe.run_coupon`'s result."""
    pv, tr, s, c = r["pivot"], r["tracking"], r["session"], r["config"]
    tip = ", ".join(f"{v:.2f}" for v in pv["tip_in_ball_mm"])
    rows = [
        ("session", f"{s['presses']} dimples, table {s['table_height_m']:g} m, {_fmt(s['duration_s'], 1)} s simulated, seed {c['seed']}"),
        ("ceiling", c["ceiling"]),
        ("LED map", f"{c['led_map']} (installation error {c['led_error_mm']:g} mm/axis, autocal {'on' if c['use_autocal'] else 'off'})"),
        ("pivot calibration", f"hole {pv['hole']}, {pv['poses']:,} poses over {pv['duration_s']:g} s; residual RMS {_fmt(pv['pivot_residual_rms_mm'])} mm"),
        ("tip offset", f"({tip}) mm in the ball frame; error {_fmt(pv['tip_offset_error_mm'])} mm against the truth"),
        ("coupon tip error", f"{_pair(r)} (the paper: {probe.PAPER_MEAN_ERROR_MM:g} mm mean), {c['hold_s']:g} s presses, {_fmt(tr['estimates_per_press_mean'], 0)} estimates each"),
        ("  true tip offset", _pair(r["with_true_offset"])),
        ("  one estimate per press", _pair(r["single_estimate"])),
        ("  dwell average", _pair(r["dwell_average"])),
        ("  true poses", _pair(r["with_true_poses"])),
        ("tracking at presses", f"position error {_fmt(tr['position_error_at_presses_mean_mm'])} mm, orientation {_fmt(tr['orientation_error_at_presses_mean_deg'], 4)} deg (means); {_fmt(tr['estimates_per_second'], 0)} estimates/s, lost lock {tr['lost_lock']}"),
        ("wall time", f"{_fmt(r['wall_seconds'], 2)} s"),
    ]
    w = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{w}}  {v}" for k, v in rows)


def run(args: argparse.Namespace) -> int:
    ceiling = load_layout(args.layout)  # a bad layout file fails here, before any run
    if args.leds:
        from ..fileio import check_output_set

        check_output_set(args.leds)  # a leds.json of an --out folder: from one finished run
    opts: dict[str, Any] = dict(led_error_mm=args.led_error_mm, led_database=args.leds, hold_s=args.hold_s, table_height_m=args.table_height_m)
    if ceiling is not None:
        opts["ceiling"] = ceiling
    result = probe.run_coupon(seed=args.seed, led_map=args.led_map, **opts)
    if args.contributions:
        contrib = probe.contributions(seed=args.seed, base=result, progress=sys.stderr.isatty(), **opts)
        result["contributions"] = contrib["summary"]
    if args.json:
        print(json.dumps(jsonable(result), allow_nan=False))
    else:
        print(table(result))
        if args.contributions:
            print("\nWhat limits it")
            w = max(len(row["case"]) for row in result["contributions"])
            for row in result["contributions"]:
                print(f"  {row['case']:<{w}}  mean {_fmt(row['mean_error_mm'])} mm, max {_fmt(row['max_error_mm'])} mm  ({row['note']})")
    sys.stdout.flush()
    return 0
