#!/usr/bin/env python3
"""Acceptance figure: tracking with the bench-calibrated camera model vs the model built from the
unit's true optics vs the fitted pinhole alone, averaged over seeds (one seed's error metric
varies by ±30 % with the LED sequence, so a single run cannot resolve a 10 % difference).

Usage: scripts/compare_camera_models.py [--seeds 1-6] [--path walk] [--duration 60]
Each seed is its own unit (its own true optics): ``hiball calibrate --seed N`` on the simulated
goniometer, then ``hiball simulate --seed N`` with each camera model. Prints a row per seed and
the means.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

MODELS = [("true optics (3x4 + table fitted to the truth)", ["--camera", "true-optics"]), ("bench calibration (hiball calibrate)", None), ("fitted pinhole (3x4 alone)", ["--camera", "fitted-pinhole"])]


def seeds(text: str) -> list[int]:
    if "-" in text:
        a, b = text.split("-", 1)
        return list(range(int(a), int(b) + 1))
    return [int(s) for s in text.split(",")]


def hiball(*args: str) -> dict:
    out = subprocess.run([sys.executable, "-m", "hiball.cli", *args, "--json"], check=True, capture_output=True, text=True).stdout
    return json.loads(out)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=seeds, default=seeds("1-6"))
    ap.add_argument("--path", default="walk")
    ap.add_argument("--duration", default="60")
    a = ap.parse_args()
    rows: dict[str, list[float]] = {name: [] for name, _ in MODELS}
    with tempfile.TemporaryDirectory() as tmp:
        for s in a.seeds:
            cam = Path(tmp) / f"cam{s}.json"
            hiball("calibrate", "--seed", str(s), "--out", str(cam))
            line = [f"seed {s}:"]
            for name, flags in MODELS:
                flags = flags or ["--camera-file", str(cam)]
                d = hiball("simulate", "--path", a.path, "--duration", a.duration, "--seed", str(s), *flags)
                rows[name].append(float(d["error_metric_rms"]))
                line.append(f"{d['error_metric_rms']:.3f}")
            print(" ".join(line), "mm (error metric RMS: true optics, bench, pinhole)", flush=True)
    means = {name: sum(v) / len(v) for name, v in rows.items()}
    ref = means[MODELS[0][0]]
    for name, m in means.items():
        print(f"mean {name}: {m:.3f} mm ({m / ref:.3f}x the true optics)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
