#!/usr/bin/env python3
"""Figure printer: the information (Cramér–Rao) bound of a still pose over the room, as a σ map.

For a still, upright ball (yaw ``--yaw-deg`` about the vertical, 0 by default: the ball's axes
along the world's, as the built-in ``stationary`` path stands) at every point of a grid under the
built-in ceiling, at standing (1.7 m) and crouching (1.0 m) height: the bound σ of position (mm,
√trace of the position block of J⁻¹) and orientation (deg) for ``--duration`` seconds of the
readings the tracker's selection makes at the reading rate of the cycle times AGC's drives take
(``hiball._hiball.information_bound_map``; ``--every-pair`` reads every visible view–LED pair in
turn instead). The bound for T seconds is the 1-second one divided by √T. The camera is the design
ball's pinhole model, the noise the sensor's noise budget with the lab's background light.

Prints each map (rows: y, columns: x) and writes a PNG of the four maps (``--png``). Not a test.

    python scripts/eval/crlb_map.py [--step 0.25] [--duration 1] [--png crlb_map.png]
"""

from __future__ import annotations

import argparse
import math
import sys
from typing import Any

import numpy as np

from hiball import _hiball
from hiball.fileio import save_figure

HEIGHTS_M = (1.7, 1.0)
# The lab's background light on each LEPD, A (the simulated lab's default, `LabConfig`).
LAB_BACKGROUND_A = 20e-9
# A grid point is under the ceiling when an LED lies within this distance across, m.
REACH_M = 0.35


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--step", type=float, default=0.25, help="grid spacing, m")
    ap.add_argument("--inset", type=float, default=0.1, help="keep grid points this far inside the ceiling, m")
    ap.add_argument("--duration", type=float, default=1.0, help="seconds of readings the bound is for")
    ap.add_argument("--yaw-deg", type=float, default=0.0)
    ap.add_argument("--every-pair", action="store_true")
    ap.add_argument("--png", default="crlb_map.png", help="where to write the plot ('' for none)")
    a = ap.parse_args()
    if not (a.step > 0 and a.duration > 0 and math.isfinite(a.yaw_deg)):
        print("crlb_map: --step and --duration must be > 0, --yaw-deg finite", file=sys.stderr)
        return 2
    ceiling = _hiball.Ceiling.unc_default()
    (x0, y0), (x1, y1) = ceiling.bounds_xy()
    xs = np.arange(x0 + a.inset, x1 - a.inset + 1e-9, a.step)
    ys = np.arange(y0 + a.inset, y1 - a.inset + 1e-9, a.step)
    # Points not under the ceiling (no LED within REACH_M across) are left out of the maps.
    under = np.array([[len(ceiling.leds_in_box((x - REACH_M, y - REACH_M), (x + REACH_M, y + REACH_M))) > 0 for x in xs] for y in ys])
    maps: dict[float, dict[str, Any]] = {}
    for h in HEIGHTS_M:
        maps[h] = dict(_hiball.information_bound_map(
            xs, ys, h, math.radians(a.yaw_deg), duration_s=a.duration, background_a=LAB_BACKGROUND_A, every_pair=a.every_pair
        ))
        for key in ("sigma_position_mm", "sigma_orientation_deg", "readings_per_s", "views"):
            maps[h][key][~under] = np.nan
    plan = "every visible view-LED pair in turn" if a.every_pair else "the tracker's selection"
    print(f"Cramér–Rao bound of a still pose, {a.duration:g} s of readings ({plan}), ball upright, yaw {a.yaw_deg:g} deg")
    for h, m in maps.items():
        for key, unit in (("sigma_position_mm", "position sigma, mm"), ("sigma_orientation_deg", "orientation sigma, deg")):
            v = m[key]
            fin = v[np.isfinite(v)]
            undetermined = int((np.isinf(v) & under).sum())
            print(f"\nheight {h} m, {unit}: median {np.median(fin):.4g}, p90 {np.percentile(fin, 90):.4g}, min {fin.min():.4g}, max {fin.max():.4g} over {int(under.sum())} points under the ceiling ({undetermined} undetermined)")
            print("  y\\x  " + " ".join(f"{x:6.2f}" for x in xs))
            for j, y in enumerate(ys):
                cells = ("    --" if not under[j, i] else f"{v[j, i]:6.3f}" if key == "sigma_position_mm" else f"{v[j, i] * 1e3:6.2f}" for i in range(len(xs)))
                print(f"{y:6.2f} " + " ".join(cells))
            if key == "sigma_orientation_deg":
                print("  (orientation in millidegrees)")
        r = m["readings_per_s"][under]
        print(f"height {h} m: readings/s median {np.median(r):.0f} (min {r.min():.0f}, max {r.max():.0f}); views with a candidate median {np.median(m['views'][under]):.0f}")
    if a.png:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, axes = plt.subplots(2, 2, figsize=(9, 11), constrained_layout=True)
        extent = (xs[0] - a.step / 2, xs[-1] + a.step / 2, ys[0] - a.step / 2, ys[-1] + a.step / 2)
        for row, h in enumerate(HEIGHTS_M):
            for col, (key, label) in enumerate((("sigma_position_mm", "σ position, mm"), ("sigma_orientation_deg", "σ orientation, deg"))):
                ax = axes[row][col]
                im = ax.imshow(maps[h][key], origin="lower", extent=extent, cmap="viridis", aspect="equal")
                ax.set_title(f"{label} — height {h} m, {a.duration:g} s")
                ax.set_xlabel("x, m")
                ax.set_ylabel("y, m")
                fig.colorbar(im, ax=ax)
        save_figure(fig, a.png, dpi=110)
        print(f"\nwrote {a.png}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
