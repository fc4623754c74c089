"""The survey's two gauges on one simulated recording, and how far apart they put the map:

    python scripts/eval/survey_gauge.py RECORDING.mcap [--reference-leds 4] [--reference-sigma-mm 0.05]

The default gauge (a prior on every LED at its design position with the installation σ) puts the
map where the design's LEDs are on average: its frame is off the truth by the mean installation
error of the LEDs read, about σ_true/√N per axis in translation. The other gauge holds a few
reference LEDs at surveyed positions (here: the simulator's truth plus the stated survey error,
a reference file as a surveyor would give it). Theory: the two maps differ by the rigid motion
between the design and the truth over the LEDs read; this prints both.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile

import numpy as np

from hiball import batch, metrics


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("recording")
    ap.add_argument("--reference-leds", type=int, default=4)
    ap.add_argument("--reference-sigma-mm", type=float, default=0.05)
    ap.add_argument("--seed", type=int, default=1, help="seed of the reference survey's error")
    a = ap.parse_args()
    design_run = batch.survey(a.recording)
    the_lab = batch.recorded_lab(design_run["notes"])
    if the_lab is None:
        raise SystemExit("the recording's lab cannot be rebuilt (not made by hiball simulate --record)")
    true = np.asarray(the_lab.true_led_positions(), float)
    design = np.asarray(design_run["design_positions_m"], float)
    counts = np.asarray(design_run["led_readings"])
    read = counts >= 50
    idx = np.flatnonzero(read)
    # Reference LEDs spread over the read area: the extremes in x + y, x − y, and their mirror.
    xy = design[idx, :2]
    picks = []
    for v in (xy[:, 0] + xy[:, 1], -(xy[:, 0] + xy[:, 1]), xy[:, 0] - xy[:, 1], -(xy[:, 0] - xy[:, 1])):
        picks.append(int(idx[int(np.argmax(v))]))
    picks = list(dict.fromkeys(picks))[: a.reference_leds]
    rng = np.random.default_rng(a.seed)
    sig = a.reference_sigma_mm * 1e-3
    ref = {"format": "hiball-reference-leds", "leds": [{"led": i, "position_m": (true[i] + rng.normal(0, sig, 3)).tolist(), "sigma_m": sig} for i in picks]}
    path = os.path.join(tempfile.mkdtemp(prefix="hiball-ref-"), "reference.json")
    with open(path, "w") as f:
        json.dump(ref, f)
    ref_run = batch.survey(a.recording, reference=path)
    for name, r in (("design prior", design_run), (f"{len(picks)} reference LEDs", ref_run)):
        s = batch.survey_scores(r, the_lab)
        print(
            f"{name}: LED error {s['led_error_rms_mm_final']:.4f} mm (read >= 50), {s['led_error_rms_mm_final_rigid']:.4f} mm after a rigid fit; "
            f"frame {s['frame_offset_mm']:.4f} mm, {s['frame_rotation_deg']:.5f} deg; fit passed {r['fit']['passed']}"
        )
    a_map = np.asarray(design_run["led_positions_m"])[read]
    b_map = np.asarray(ref_run["led_positions_m"])[read]
    between = metrics.rigid_fit(a_map, b_map)
    # The design gauge puts the map's frame on the design's over every LED solved for: off the
    # truth by the similarity between the design and the truth over those LEDs.
    solved = counts > 0
    theory = metrics.rigid_fit(design[solved], true[solved])
    mean_err = (true[solved] - design[solved]).mean(axis=0)
    n = int(solved.sum())
    sigma_true = float(json.loads(the_lab.config_json())["led_error_sigma_m"])
    print(
        f"the two maps differ by {between['translation_m'] * 1e3:.4f} mm, {between['rotation_deg']:.5f} deg (rigid fit over the {int(read.sum())} LEDs read >= 50 times); "
        f"theory: the design differs from the truth over the {n} LEDs solved for by {theory['translation_m'] * 1e3:.4f} mm, {theory['rotation_deg']:.5f} deg "
        f"(mean installation error {np.linalg.norm(mean_err) * 1e3:.4f} mm; expected sigma_true*sqrt(3/N) = {sigma_true * 1e3 * math.sqrt(3.0 / n):.4f} mm)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
