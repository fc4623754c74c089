#!/usr/bin/env python3
"""Figure printer: the filter with the pose–LED cross-covariances of the most recently read LEDs
kept (``FilterParams::correlated_leds``, the default) against the paper's per-LED filter, which
drops them after every reading (§5.4; ``correlated_leds = 0``), on the shipped defaults: each
ball acquired from nothing, the unit's bench calibration as the camera, the multiple-model
filter.

For each seed, the walk (``--duration`` simulated seconds, the lab's LEDs off their design
positions as the lab's default says) and, per setting: the position RMSE, the LED map's error
after the walk (LEDs measured at least 50 times) and its shape (the same after the best-fit rigid
motion). Seeds are split in two: the ones a default is chosen on (``--choose``) and the ones it is
reported on (``--report``), which the choice never looked at. Not a test: it prints a table.

    python scripts/eval/cross_covariances.py [--duration 60] [--choose 1,2,3,4] [--report 5,6,7,8]
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from typing import Any

from hiball import lab as lab_mod
from hiball.commands.simulate import run_path


def one(seed: int, duration_s: float, correlated: int | None) -> dict[str, float]:
    tuning = None if correlated is None else {"filter": {"correlated_leds": correlated}}
    s, _, _ = run_path("walk", duration_s, seed, tuning=tuning)
    return {
        "rmse_mm": float(s["position_rmse_mm"]),
        "led_mm": float(s["led_error_rms_mm_final"]),
        "shape_mm": float(s["led_error_rms_mm_final_rigid"]),
    }


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--duration", type=float, default=60.0, help="simulated seconds of walk per run (default: 60)")
    p.add_argument("--choose", default="1,2,3,4", help="seeds the default is chosen on (default: 1,2,3,4)")
    p.add_argument("--report", default="5,6,7,8", help="held-out seeds it is reported on (default: 5,6,7,8)")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    args = p.parse_args()
    started = time.perf_counter()
    kept = int(lab_mod.tracker_config()["filter"]["correlated_leds"])
    groups = {"choose": [int(s) for s in args.choose.split(",") if s], "report": [int(s) for s in args.report.split(",") if s]}
    out: dict[str, Any] = {"duration_s": args.duration, "default_correlated_leds": kept, "groups": {}}
    for name, seeds in groups.items():
        rows = []
        for seed in seeds:
            rows.append({"seed": seed, "kept": one(seed, args.duration, None), "dropped": one(seed, args.duration, 0)})
        out["groups"][name] = rows
    if args.json:
        print(json.dumps(out))
        return 0
    print(f"walk, {args.duration:g} simulated s per run, shipped defaults; kept = correlated_leds {kept}, dropped = 0\n")
    print(f"{'seeds':<8} {'seed':>4}  {'RMSE mm kept/dropped':>22}  {'LED mm kept/dropped':>21}  {'shape mm kept/dropped':>23}")
    for name, rows in out["groups"].items():
        for r in rows:
            k, d = r["kept"], r["dropped"]
            print(f"{name:<8} {r['seed']:>4}  {k['rmse_mm']:>10.3f} / {d['rmse_mm']:<9.3f}  {k['led_mm']:>9.3f} / {d['led_mm']:<9.3f}  {k['shape_mm']:>10.3f} / {d['shape_mm']:<9.3f}")
        if rows:
            med = {f"{s}_{q}": statistics.median(r[s][q] for r in rows) for s in ("kept", "dropped") for q in ("rmse_mm", "led_mm", "shape_mm")}
            print(
                f"{name:<8} {'med':>4}  {med['kept_rmse_mm']:>10.3f} / {med['dropped_rmse_mm']:<9.3f}  {med['kept_led_mm']:>9.3f} / {med['dropped_led_mm']:<9.3f}  "
                f"{med['kept_shape_mm']:>10.3f} / {med['dropped_shape_mm']:<9.3f}"
            )
    print(f"\n({time.perf_counter() - started:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
