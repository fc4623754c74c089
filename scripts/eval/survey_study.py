"""The ceiling survey and the smoother, measured end to end with the product's own commands:

    python scripts/eval/survey_study.py [--seed 3] [--duration 300] [--work DIR] [--smooth-paths walk,vigorous]

1. ``hiball simulate --path walk --duration D --seed S --record survey.mcap --out online`` (the
   recording, its wall time and size; ``online/leds.json`` is what online autocalibration learned
   over the same walk).
2. ``hiball survey survey.mcap --out surveyed.json --json`` under ``/usr/bin/time -v`` (wall time
   and peak resident size; the LED map against the truth, the frame).
3. On each map (design, online, surveyed): ``hiball simulate --path walk --duration 60 --seed S
   [--leds MAP] --json`` (walk RMSE) and ``hiball coupon --seed S [--leds MAP | --led-map design]
   --json`` (mean tip error).
4. For each smoothing path: ``hiball simulate --path P --duration 60 --seed S --record P.mcap`` and
   ``hiball smooth P.mcap --out P.tum --json``: SCAAT's RMSE over the batch's on the same readings.

Each figure is printed with the command that gave it.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
from typing import Any


def run(cmd: list[str], timed: bool = False) -> tuple[dict[str, Any], dict[str, float]]:
    full = (["/usr/bin/time", "-v"] if timed else []) + cmd
    print("$ " + " ".join(cmd), file=sys.stderr, flush=True)
    r = subprocess.run(full, capture_output=True, text=True)
    if r.returncode != 0:
        raise SystemExit(f"failed ({r.returncode}): {' '.join(cmd)}\n{r.stderr[-2000:]}")
    times: dict[str, float] = {}
    if timed:
        m = re.search(r"Elapsed \(wall clock\) time \(h:mm:ss or m:ss\): (\S+)", r.stderr)
        if m:
            parts = [float(x) for x in m.group(1).split(":")]
            times["wall_s"] = sum(p * 60 ** (len(parts) - 1 - i) for i, p in enumerate(parts))
        m = re.search(r"Maximum resident set size \(kbytes\): (\d+)", r.stderr)
        if m:
            times["max_rss_mb"] = int(m.group(1)) / 1024
        for key, pat in (("user_s", r"User time \(seconds\): (\S+)"), ("system_s", r"System time \(seconds\): (\S+)")):
            m = re.search(pat, r.stderr)
            if m:
                times[key] = float(m.group(1))
    out = json.loads(r.stdout) if r.stdout.strip().startswith("{") else {}
    return out, times


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--duration", type=float, default=300.0)
    ap.add_argument("--work", default=None)
    ap.add_argument("--smooth-paths", default="walk,vigorous")
    ap.add_argument("--smooth-duration", type=float, default=60.0)
    a = ap.parse_args()
    work = a.work or tempfile.mkdtemp(prefix="hiball-survey-")
    os.makedirs(work, exist_ok=True)
    s = str(a.seed)
    hb = ["hiball"]
    rec = os.path.join(work, "survey.mcap")
    online = os.path.join(work, "online")
    surveyed = os.path.join(work, "surveyed.json")
    sim, t_sim = run(hb + ["simulate", "--path", "walk", "--duration", str(a.duration), "--seed", s, "--record", rec, "--out", online, "--json"], timed=True)
    print(f"recording: {a.duration:g} s walk in {t_sim['wall_s']:.1f} s wall ({a.duration / t_sim['wall_s']:.1f}x real time), {os.path.getsize(rec) / 1e6:.1f} MB, {sim['record']['measurements']} measurements")
    print(f"online map after the walk: LED error {sim['led_error_rms_mm_final']:.3f} mm (read >= 50), {sim['led_error_rms_mm_final_all_measured']:.3f} mm (all read), {sim['led_error_rms_mm_final_rigid']:.3f} mm (rigid fit)")
    sv, t_sv = run(hb + ["survey", rec, "--out", surveyed, "--json", "--quiet"], timed=True)
    print(
        f"survey: LED error {sv['led_error_rms_mm_initial']:.3f} -> {sv['led_error_rms_mm_final']:.4f} mm (read >= 50), "
        f"{sv['led_error_rms_mm_final_all_measured']:.4f} mm (all read), {sv['led_error_rms_mm_final_rigid']:.4f} mm (rigid fit); "
        f"frame {sv['frame_offset_mm']:.4f} mm, {sv['frame_rotation_deg']:.5f} deg; chi2/dof {sv['chi2_per_dof']:.3f}; error/sigma RMS {sv.get('led_error_over_sigma_rms', float('nan')):.2f}; "
        f"{sv['readings']} readings; wall {t_sv['wall_s']:.1f} s (user {t_sv.get('user_s', 0):.0f} s), peak RSS {t_sv['max_rss_mb']:.0f} MB"
    )
    maps = {"design": None, "online": os.path.join(online, "leds.json"), "surveyed": surveyed}
    for name, path in maps.items():
        extra = [] if path is None else ["--leds", path]
        w, _ = run(hb + ["simulate", "--path", "walk", "--duration", "60", "--seed", s, *extra, "--json"])
        c, _ = run(hb + ["coupon", "--seed", s, *(extra if path else ["--led-map", "design"]), "--json"])
        cm = c["mean_error_mm"]
        print(f"map {name}: walk 60 s position RMSE {w['position_rmse_mm']:.3f} mm, noise {w.get('noise_position_std_mm', float('nan')):.3f} mm; coupon mean {cm:.3f} mm")
    for p in [x for x in a.smooth_paths.split(",") if x]:
        r = os.path.join(work, f"{os.path.basename(p).replace('.tum', '')}.mcap")
        run(hb + ["simulate", "--path", p, "--duration", str(a.smooth_duration), "--seed", s, "--record", r, "--json"])
        sm, t_sm = run(hb + ["smooth", r, "--out", r.replace(".mcap", ".tum"), "--json", "--quiet"], timed=True)
        print(
            f"smooth {p}: batch {sm['position_rmse_mm']:.4f} mm / {sm['orientation_rmse_deg']:.5f} deg, "
            f"SCAAT {sm['scaat_position_rmse_mm']:.4f} mm / {sm['scaat_orientation_rmse_deg']:.5f} deg, "
            f"SCAAT/batch {sm['scaat_over_batch_position']:.3f} (position), {sm['scaat_over_batch_orientation']:.3f} (orientation); wall {t_sm['wall_s']:.1f} s"
        )
    print(f"(files in {work})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
