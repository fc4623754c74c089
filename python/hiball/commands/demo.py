"""``hiball demo``: the default lab, the built-in paths, our figures beside the paper's, and plots.

    hiball demo                      # writes ./hiball-demo/
    hiball demo --duration 20 --out /tmp/demo --json

For every built-in path (``stationary``, ``slow``, ``walk``, ``vigorous``) the SCAAT tracker runs
closed-loop against the simulated lab (as :mod:`hiball.commands.simulate` does) and is scored
against the simulator's truth. The comparison table quotes the paper's figures (§1, §6.1.2,
§6.1.3) beside ours: rate and compute time from ``walk``, noise from ``stationary`` (plain
standard deviation) and ``walk`` (2 Hz high-pass), absolute error from both, LED calibration from
``walk``. The folder gets per path: position error, orientation error, noise spectrum, LED error
histogram and top view PNGs, plus ``demo.json`` (every figure) and ``summary.md`` (the tables).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import textwrap
from typing import Any

from .. import metrics, motion
from ._checks import input_file, interruptible, load_layout, output_folder, progress_bar
from .._hiball import Ceiling, identity_for_ceiling
from ..fileio import begin_output_set, finish_output_set, stamped, write_text_atomic
from .simulate import jsonable, positive_float, run_path, seed_int

#: Widest line of the printed tables, characters: longer notes go under a table as footnotes.
TABLE_WIDTH = 100

#: The paths the demo runs, in order. The moving paths run first; ``stationary`` then starts from
#: the LED database the ``walk`` run learned, because the paper's stationary figure (§6.1.2) was
#: taken on a system in daily use, whose LED positions autocalibration had long refined.
DEMO_PATHS = ("walk", "slow", "vigorous", "stationary")


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "demo",
        help="track every built-in path, compare with the paper, write plots",
        description="Run the SCAAT tracker on the default simulated lab for every built-in path, print "
        "our figures beside the paper's (rate, latency, noise, absolute error, LED calibration) and "
        "write plots to a folder.",
    )
    p.add_argument("--out", type=output_folder, default="hiball-demo", metavar="DIR", help="folder for the plots and figures (default: ./hiball-demo)")
    p.add_argument("--duration", type=positive_float, default=60.0, metavar="S", help="simulated seconds per path (default: 60)")
    p.add_argument("--seed", type=seed_int, default=1, metavar="N", help="seed (default: 1)")
    p.add_argument("--paths", default=",".join(DEMO_PATHS), metavar="NAMES", help=f"comma-separated built-in paths (default: {','.join(DEMO_PATHS)})")
    p.add_argument("--layout", type=input_file, default=None, metavar="FILE.toml", help="ceiling layout file (default: the built-in UNC lab)")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of tables")
    p.set_defaults(func=run)


def _f(v: Any, fmt: str) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "n/a"
    return format(v, fmt)


def comparison(results: dict[str, dict[str, Any]]) -> list[dict[str, str]]:
    """Rows ``quantity``, ``paper``, ``ours``, ``note``: our figures beside the paper's."""
    still = results.get("stationary")
    moving_name = "walk" if "walk" in results else next((n for n in results if n != "stationary"), None)
    moving = results.get(moving_name) if moving_name else None
    rate_src = moving or still
    rate_name = moving_name if moving else "stationary"
    rows: list[dict[str, str]] = []
    if rate_src is not None:
        rows.append({"quantity": "estimate rate", "paper": "> 2,000 /s (§1)", "ours": f"{_f(rate_src['estimates_per_second'], ',.0f')} /s", "note": f"updates per simulated second, {rate_name}"})
        rows.append({"quantity": "latency", "paper": "< 1 ms (§1)", "ours": f"{_f(rate_src['compute_us_per_update'], '.1f')} µs", "note": "compute time per estimate only (wall time of the closed loop, simulator included, / updates); not sensor or transport time"})
    if still is not None:
        seeded = " (LEDs as learned by the walk run)" if still.get("config", {}).get("led_database") else " (LEDs at their design positions)"
        rows.append({"quantity": "noise, still", "paper": "≈ 0.2 mm, 0.03° (§6.1.2)", "ours": f"{_f(still['noise_position_std_mm'], '.3f')} mm, {_f(still['noise_orientation_std_deg'], '.4f')}°", "note": "std of the estimates, RMS over axes; stationary" + seeded})
    if moving is not None:
        rows.append({"quantity": "noise, moving", "paper": "comparable, ≈ 0.2 mm, 0.03° (§6.1.2)", "ours": f"{_f(moving['noise_position_std_mm'], '.3f')} mm, {_f(moving['noise_orientation_std_deg'], '.4f')}°", "note": f"2 Hz high-pass of the tracking error, RMS over axes; {moving_name}"})
    for name, r in (("stationary", still), (moving_name, moving)):
        if r is not None:
            rows.append({"quantity": f"absolute error, {name}", "paper": "0.5 mm (§6.1.3)", "ours": f"{_f(r['position_rmse_mm'], '.2f')} mm RMS, {_f(r['orientation_rmse_deg'], '.3f')}°", "note": "ours against the simulator's truth; the paper's at a probe tip against a milled coupon"})
    if moving is not None:
        rows.append({"quantity": "LED calibration", "paper": "refined online (§5.4; no figure)", "ours": f"{_f(moving['led_error_rms_mm_initial'], '.2f')} → {_f(moving['led_error_rms_mm_final'], '.2f')} mm RMS", "note": f"3-D error, LEDs measured ≥ {metrics.MIN_LED_UPDATES} times ({moving[f'leds_measured_{metrics.MIN_LED_UPDATES}']}), {moving_name}"})
        rows.append({"quantity": "LED map shape", "paper": "", "ours": f"{_f(moving['led_error_rms_mm_initial_rigid'], '.2f')} → {_f(moving['led_error_rms_mm_final_rigid'], '.2f')} mm RMS", "note": f"the same after the best-fit rigid motion onto the truth; the map as a whole moved {_f(moving['led_map_rotation_deg'], '.3f')}°, {_f(moving['led_map_translation_mm'], '.2f')} mm"})
    lost = sum(int(r["lost_lock"]) for r in results.values())
    rows.append({"quantity": "lost lock", "paper": "does not lose lock (§6.1.1)", "ours": f"{lost}", "note": paths_phrase(len(results))})
    return rows


def paths_phrase(n: int) -> str:
    """``"over the one path"`` / ``"over all 4 paths"``."""
    return "over the one path" if n == 1 else f"over all {n} paths"


#: The per-path table's columns, in two printed tables: errors, then noise, LEDs and cost.
PER_PATH_GROUPS = (
    ("path", "est/s", "pos RMSE mm", "pos peak mm", "ori RMSE °", "metric RMS mm", "metric peak mm", "lost lock"),
    ("path", "noise mm", "noise °", "LED mm", "LED shape mm", "rejected", "wall s"),
)


def per_path_rows(results: dict[str, dict[str, Any]]) -> list[dict[str, str]]:
    """One row per path with its main figures."""
    rows = []
    for name, r in results.items():
        rows.append(
            {
                "path": name,
                "est/s": _f(r["estimates_per_second"], ",.0f"),
                "pos RMSE mm": _f(r["position_rmse_mm"], ".2f"),
                "pos peak mm": _f(r["position_peak_mm"], ".2f"),
                "ori RMSE °": _f(r["orientation_rmse_deg"], ".3f"),
                "metric RMS mm": _f(r["error_metric_rms"], ".2f"),
                "metric peak mm": _f(r["error_metric_peak"], ".2f"),
                "noise mm": _f(r["noise_position_std_mm"], ".3f"),
                "noise °": _f(r["noise_orientation_std_deg"], ".4f"),
                "LED mm": f"{_f(r['led_error_rms_mm_initial'], '.2f')}→{_f(r['led_error_rms_mm_final'], '.2f')}",
                "LED shape mm": f"{_f(r['led_error_rms_mm_initial_rigid'], '.2f')}→{_f(r['led_error_rms_mm_final_rigid'], '.2f')}",
                "rejected": f"{r['rejected']:,}",
                "lost lock": str(r["lost_lock"]),
                "wall s": _f(r["wall_seconds"], ".2f"),
            }
        )
    return rows


def render(rows: list[dict[str, str]], markdown: bool = False, keys: tuple[str, ...] | None = None) -> str:
    """A plain-text (or Markdown) table of ``rows`` (of the columns ``keys``, default all). In
    plain text no line ends in spaces, and a ``note`` column whose notes would make a line wider
    than :data:`TABLE_WIDTH` is printed as numbered footnotes under the table instead."""
    if not rows:
        return ""
    keys = tuple(keys or rows[0])
    if markdown:
        lines = ["| " + " | ".join(keys) + " |", "|" + "|".join("---" for _ in keys) + "|"]
        lines += ["| " + " | ".join(r[k] for k in keys) + " |" for r in rows]
        return "\n".join(lines)
    notes: list[str] = []
    shown = [dict(r) for r in rows]
    if "note" in keys:
        w = {k: max(len(k), *(len(r[k]) for r in rows)) for k in keys}
        if sum(w.values()) + 2 * (len(keys) - 1) > TABLE_WIDTH:
            keys = tuple(k for k in keys if k != "note")
            for r in shown:
                if r.get("note"):
                    notes.append(r["note"])
                    r[keys[0]] = f"{r[keys[0]]} [{len(notes)}]"
    w = {k: max(len(k), *(len(r[k]) for r in shown)) for k in keys}
    lines = ["  ".join(k.ljust(w[k]) for k in keys), "  ".join("-" * w[k] for k in keys)]
    lines += ["  ".join(r[k].ljust(w[k]) for k in keys) for r in shown]
    for i, note in enumerate(notes, 1):
        lines.append(textwrap.fill(note, TABLE_WIDTH, initial_indent=f"[{i}] ", subsequent_indent=" " * (len(str(i)) + 3)))
    return "\n".join(line.rstrip() for line in lines)


def run(args: argparse.Namespace) -> int:
    from .. import plots_run  # matplotlib is imported only when plots are made

    names = [n.strip() for n in args.paths.split(",") if n.strip()]
    unknown = [n for n in names if n not in motion.GENERATED_PATH_NAMES]
    if not names or unknown:
        raise ValueError(f"--paths: unknown path(s) {', '.join(unknown) or '(none given)'}; built-in paths: {', '.join(motion.GENERATED_PATH_NAMES)}")
    ceiling = load_layout(args.layout)  # a bad layout file fails here, before any run
    # What every file the demo writes belongs to: the ceiling, the simulated seed, the software.
    identity = json.loads(identity_for_ceiling(ceiling if ceiling is not None else Ceiling.unc_default(), int(args.seed)))
    results: dict[str, dict[str, Any]] = {}
    plots: dict[str, list[str]] = {}
    learned: str | None = None
    # The folder's files are written as one set (fileio.begin_output_set): until its manifest.json
    # says the demo finished, readers refuse them (walk-leds.json as --leds, for one).
    fixed = ["walk-leds.json", "demo.json", "summary.md"]
    run_id: str | None = None
    for name in progress_bar(iterable=names, desc="hiball demo", unit="path"):
        seed_db = learned if name == "stationary" else None
        # On a helper thread, so Ctrl-C stops the demo at once, not when this path's run ends.
        summary, run_log, the_lab = interruptible(run_path, name, args.duration, args.seed, led_database=seed_db, layout=args.layout, ceiling=ceiling)
        # The folder is made only once there is something to put in it: an interrupted demo
        # leaves no empty folder behind.
        if run_id is None:
            run_id = begin_output_set(args.out, fixed)
        if name == "walk":
            learned = os.path.join(args.out, "walk-leds.json")
            write_text_atomic(learned, run_log["led_database_json"])
        series = summary.pop("series")
        with stamped(identity):
            plots[name] = plots_run.write_run_plots(series, args.out, prefix=f"{name}-", label=f"{name}, {summary['duration_s']:g} s", ceiling_xy=the_lab.ceiling.positions()[:, :2])
        results[name] = summary
    comp = comparison(results)
    table = per_path_rows(results)
    lab_name = "default lab" if args.layout is None else f"lab on {args.layout}"
    report = {"identity": identity, "out": os.path.abspath(args.out), "layout": args.layout, "comparison": comp, "paths": results, "plots": plots}
    write_text_atomic(os.path.join(args.out, "demo.json"), json.dumps(jsonable(report), indent=1, allow_nan=False) + "\n")
    md = (
        f"# hiball demo ({lab_name}, seed {args.seed}, {args.duration:g} s per path)\n\n"
        f"<!-- identity: {json.dumps(identity, sort_keys=True)} -->\n\n## Ours beside the paper\n\n{render(comp, True)}\n\n"
        f"## Per path\n\n{render(table, True)}\n"
    )
    write_text_atomic(os.path.join(args.out, "summary.md"), md)
    written = (["walk-leds.json"] if learned else []) + [os.path.basename(f) for fs in plots.values() for f in fs] + ["demo.json", "summary.md"]
    if run_id is None:  # (no path ran: refused above, but the set is still closed)
        run_id = begin_output_set(args.out, fixed)
    finish_output_set(args.out, run_id, written)
    if args.json:
        print(json.dumps(jsonable(report), allow_nan=False))
        return 0
    print(f"hiball demo: {lab_name}, seed {args.seed}, {args.duration:g} simulated s per path\n")
    print("Ours beside the paper")
    print(render(comp))
    print("\n" + textwrap.fill(
        "Per path (errors against the simulator's truth; LED: RMS initial→final over LEDs measured ≥ 50 times; "
        "LED shape: the same after a best-fit rigid motion of the map)", TABLE_WIDTH))
    print("\n\n".join(render(table, keys=keys) for keys in PER_PATH_GROUPS))
    n = sum(len(v) for v in plots.values())
    print(f"\n{n} plots, demo.json and summary.md written to {os.path.abspath(args.out)}/")
    return 0
