#!/usr/bin/env python3
"""Figure printer: the headline figures of the simulated lab, honest against privileged.

* **honest** — every default: each ball is acquired from nothing (§5.5) before it is tracked,
  with the default camera model (whatever the Rust run options say it is).
* **privileged** — the study start: the tracker is given the simulator's true start pose plus a
  small error (``start_from_truth``), and the camera model fitted to the unit's true optics
  (``--privileged-camera``, default ``true-optics``).

For each: pose noise of a still ball (stationary path) and of a moving one (walk, 2 Hz high-pass,
§6.1.2), the walk's position RMSE, the LED map's error after the walk (LEDs measured at least 50
times; the lab's LEDs are off their design positions by 3 mm per axis), and the time from the start to the first
estimate in lock. Not a test: it prints a table.

    python scripts/eval/honest_vs_privileged.py [--duration 60] [--seed 1]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from typing import Any

import numpy as np

from hiball import lab as lab_mod
from hiball.commands.simulate import run_path


def first_lock_s(run: dict[str, Any]) -> float | None:
    """Seconds from the run's start to its first estimate marked locked (``None``: never)."""
    locked = np.asarray(run["locked"], bool)
    if not locked.any():
        return None
    return float(np.asarray(run["t_s"])[np.argmax(locked)])


def figures(duration_s: float, seed: int, privileged: bool, camera: str) -> dict[str, Any]:
    # The honest runs take the camera from the run options' default (the Rust struct's).
    kwargs: dict[str, Any] = {"start_from_truth": True, "camera": camera} if privileged else {"camera": lab_mod.run_options()["camera"]}
    still, still_run, _ = run_path("stationary", duration_s, seed, **kwargs)
    walk, walk_run, _ = run_path("walk", duration_s, seed, **kwargs)
    return {
        "start": "truth" if privileged else "acquisition",
        "camera": still["config"]["camera"],
        "noise_still_mm": still["noise_position_std_mm"],
        "noise_still_deg": still["noise_orientation_std_deg"],
        "noise_moving_mm": walk["noise_position_std_mm"],
        "noise_moving_deg": walk["noise_orientation_std_deg"],
        "walk_rmse_mm": walk["position_rmse_mm"],
        "led_error_mm_initial": walk["led_error_rms_mm_initial"],
        "led_error_mm_final": walk["led_error_rms_mm_final"],
        "first_lock_still_s": first_lock_s(still_run),
        "first_lock_walk_s": first_lock_s(walk_run),
        "acquisitions_walk": walk["acquisitions"],
    }


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--duration", type=float, default=60.0, help="simulated seconds per path (default: 60)")
    p.add_argument("--seed", type=int, default=1, help="seed of the lab, paths and tracker (default: 1)")
    p.add_argument("--privileged-camera", default="true-optics", help="camera choice of the privileged runs (default: true-optics, the fit to the true optics)")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    args = p.parse_args()
    started = time.perf_counter()
    honest = figures(args.duration, args.seed, False, args.privileged_camera)
    privileged = figures(args.duration, args.seed, True, args.privileged_camera)
    # The coupon (§6.1.3): the probe's tip in the 26 dimples, on the learned LED map.
    from hiball.probe import run_coupon

    for d, opts in ((honest, {}), (privileged, {"start_from_truth": True, "camera": args.privileged_camera})):
        c = run_coupon(seed=args.seed, run_options=opts)
        d["coupon_mean_mm"], d["coupon_max_mm"] = c["mean_error_mm"], c["max_error_mm"]
    if args.json:
        print(json.dumps({"duration_s": args.duration, "seed": args.seed, "honest": honest, "privileged": privileged}))
        return 0
    default_camera = lab_mod.run_options()["camera"]
    rows = [
        ("start", "start", "{}"),
        ("camera", "camera", "{}"),
        ("noise, still (mm / deg)", ("noise_still_mm", "noise_still_deg"), "{:.4f} / {:.4f}"),
        ("noise, walking, 2 Hz high-pass (mm / deg)", ("noise_moving_mm", "noise_moving_deg"), "{:.4f} / {:.4f}"),
        (f"walk position RMSE, {args.duration:g} s (mm)", "walk_rmse_mm", "{:.3f}"),
        (f"LED error after the walk (mm, from)", ("led_error_mm_final", "led_error_mm_initial"), "{:.3f} (from {:.3f})"),
        ("first lock after the start, still (s)", "first_lock_still_s", "{:.3f}"),
        ("first lock after the start, walking (s)", "first_lock_walk_s", "{:.3f}"),
        ("acquisitions on the walk", "acquisitions_walk", "{}"),
        ("coupon tip error, mean / max (mm)", ("coupon_mean_mm", "coupon_max_mm"), "{:.3f} / {:.3f}"),
    ]

    def cell(d: dict[str, Any], key: Any, fmt: str) -> str:
        vals = [d[k] for k in key] if isinstance(key, tuple) else [d[key]]
        return "n/a" if any(v is None for v in vals) else fmt.format(*vals)

    w = max(len(r[0]) for r in rows)
    print(f"seed {args.seed}, {args.duration:g} simulated s per path; default camera {default_camera!r}\n")
    print(f"{'':<{w}}  {'honest':<22}  privileged")
    for label, key, fmt in rows:
        print(f"{label:<{w}}  {cell(honest, key, fmt):<22}  {cell(privileged, key, fmt)}")
    print(f"\n({time.perf_counter() - started:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
