"""A self-contained HTML report of the tracker in the simulated lab (``hiball report --out DIR``).

One file, ``DIR/report.html``, with every figure embedded as a base64 PNG (so it opens anywhere,
offline) and a table of our figures beside the paper's (§1, §6.1.2, §6.1.3); ``DIR/report.json``
holds the numbers. The runs, all in the default lab (or the lab on a layout file's ceiling) of
one seed:

* **walk** (the built-in path, ``duration_s``) — error over time, noise spectrum, LED
  autocalibration, innovations, the top view; its rate and compute time go in the table;
* the same walk **stepped one measurement at a time** (:class:`hiball.lab.Tracker`, the same
  loop, so the same run — checked) with the LED database read every
  :data:`SNAPSHOT_S` seconds: autocalibration's convergence over time;
* **stationary**, starting from the LED database the walk learned (as ``hiball demo`` does: the
  paper's stationary figure is from a system in daily use) — noise;
* the **coverage** of the room (:meth:`hiball.lab.Lab.coverage`, the grid ``hiball lab
  --coverage`` uses): how many views see LEDs at standing and crouching height;
* the **coupon** experiment (:mod:`hiball.probe`), with the LED map the walk learned.

Innovations: the run log carries each fused measurement's normalised innovation squared
``d² = rᵀS⁻¹r`` (``innovation_mahalanobis2``); for a consistent filter it is chi-square with 2
degrees of freedom, which the histograms show beside it.

The figures reuse :mod:`hiball.plots_run` (error over time, LED error, top view) and
:mod:`hiball.analysis` (Welch spectra); the tables reuse :mod:`hiball.commands.demo`.
"""

from __future__ import annotations

import base64
import html
import io
import json
import math
import os
import sys
import tempfile
import time
from collections.abc import Mapping
from typing import Any, Callable

import numpy as np

from . import analysis, metrics, motion
from ._hiball import identity_for_ceiling as _hiball_identity

__all__ = ["DEFAULT_DURATION_S", "FIGURES", "SNAPSHOT_S", "build_report", "led_convergence", "render_html"]

#: Simulated seconds per path by default (chosen: long enough for a Welch spectrum of five 4 s
#: segments and for autocalibration to visibly converge, short enough that the whole report takes
#: well under a minute).
DEFAULT_DURATION_S = 20.0
#: Interval between LED-database snapshots for the convergence figure, simulated seconds.
SNAPSHOT_S = 0.5
#: Every figure the report holds, in order: ``(id, caption)``.
FIGURES = [
    ("position-error", "Position error of the walk against the simulator's truth, over time"),
    ("orientation-error", "Orientation error of the walk, over time"),
    ("stationary-error", "Position error of the stationary ball, over time"),
    ("noise-spectrum-walk", "Noise spectra (Welch, §6.1.2): the walk's tracking error"),
    ("noise-spectrum-stationary", "Noise spectra (Welch, §6.1.2): the stationary ball's tracking error"),
    ("led-convergence", "LED autocalibration (§5.4): the LED map's error while walking"),
    ("led-error", "LED positions before and after the walk"),
    ("coverage", "Coverage of the room: views that see at least one LED"),
    ("innovations", "Normalised innovations squared of the fused measurements against chi-square(2)"),
    ("coupon", "The coupon experiment (§6.1.3): tip error per dimple"),
    ("top-view", "The walk, top view"),
]


# --- figures -----------------------------------------------------------------------------------


def _png_of(fig: Any) -> bytes:
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    try:
        fig.savefig(buf, format="png", dpi=100)
    finally:
        plt.close(fig)
    return buf.getvalue()


def _png_via_file(draw: Callable[[str], Any]) -> bytes:
    """Bytes of a PNG that ``draw(path)`` writes (the :mod:`hiball.plots_run` functions write files)."""
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "figure.png")
        draw(path)
        with open(path, "rb") as f:
            return f.read()


def led_convergence(the_lab: Any, duration_s: float, seed: int, snapshot_s: float = SNAPSHOT_S, min_updates: int = metrics.MIN_LED_UPDATES) -> dict[str, Any]:
    """Step the tracker over ``the_lab`` (a fresh lab) for ``duration_s``, one measurement at a
    time, reading the LED database every ``snapshot_s``. Returns ``t_s`` (K,), ``rms_mm`` (K,)
    (3-D error RMS over the LEDs measured — fused — at least ``min_updates`` times by the end, the
    set :func:`hiball.metrics.summarize` scores),
    ``rms_rigid_mm`` (the same after the best-fit rigid motion of those LEDs onto the truth: the
    map's shape), ``measured`` (K,) (LEDs updated at least once so far) and ``final_positions_m``."""
    from . import lab as lab_mod

    tracker = lab_mod.Tracker(the_lab, {"seed": int(seed)}, duration_s=duration_s, seed=int(seed))
    truth = np.asarray(the_lab.true_led_positions(), float)
    n_leds = len(truth)
    fused = np.zeros(n_leds, dtype=np.int64)  # measurements fused per LED, as hiball.metrics counts them
    snaps_t: list[float] = [0.0]
    snaps: list[np.ndarray] = [np.array(tracker.led_estimates()[0])]
    counts: list[np.ndarray] = [fused.copy()]
    next_snap = snapshot_s
    t = 0.0
    while the_lab.now_s < duration_s:  # the loop of hiball.lab.simulate, step for step
        est = tracker.step()
        t = float(est["t_s"])
        if est["kind"] == "updated":
            fused[est["led"]] += 1
        if t >= next_snap:
            snaps_t.append(t)
            snaps.append(np.array(tracker.led_estimates()[0]))
            counts.append(fused.copy())
            next_snap += snapshot_s
    snaps_t.append(t)
    snaps.append(np.array(tracker.led_estimates()[0]))
    counts.append(fused.copy())
    often = counts[-1] >= min_updates
    rms, rigid = [], []
    for p in snaps:
        e = np.linalg.norm(p[often] - truth[often], axis=1)
        rms.append(float(np.sqrt(np.mean(e * e)) * 1e3) if often.any() else float("nan"))
        rigid.append(metrics.rigid_fit(p[often], truth[often])["rms_m"] * 1e3)
    return {
        "t_s": np.array(snaps_t),
        "rms_mm": np.array(rms),
        "rms_rigid_mm": np.array(rigid),
        "measured": np.array([int((c >= 1).sum()) for c in counts]),
        "leds_scored": int(often.sum()),
        "min_updates": int(min_updates),
        "final_positions_m": snaps[-1],
    }


def _plot_convergence(conv: dict[str, Any]) -> bytes:
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(9, 4.2), layout="constrained")
    ax.plot(conv["t_s"], conv["rms_mm"], color="C0", label="LED error, RMS |estimate − truth|")
    ax.plot(conv["t_s"], conv["rms_rigid_mm"], color="C2", label="after the best-fit rigid motion of the map (its shape)")
    ax.set_xlabel("time (s)")
    ax.set_ylabel(f"LED error (mm), {conv['leds_scored']} LEDs measured ≥ {conv['min_updates']} times")
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax2 = ax.twinx()
    ax2.plot(conv["t_s"], conv["measured"], color="0.5", ls="--", lw=0.9, label="LEDs measured so far")
    ax2.set_ylabel("LEDs measured so far")
    h1, l1 = ax.get_legend_handles_labels()
    h2, l2 = ax2.get_legend_handles_labels()
    ax.legend(h1 + h2, l1 + l2, fontsize=8, loc="upper right")
    ax.set_title("LED autocalibration while walking (§5.4)")
    return _png_of(fig)


def _plot_coverage(positions: np.ndarray, counts: np.ndarray, heights: dict[str, float], led_xy: np.ndarray) -> bytes:
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(heights), figsize=(5.5 * len(heights), 5.2), layout="constrained", squeeze=False)
    seeing = (counts > 0).sum(axis=1)
    vmax = int(max(1, seeing.max()))
    for ax, (label, z) in zip(axes[0], heights.items()):
        rows = np.isclose(positions[:, 2], z)
        ax.scatter(led_xy[:, 0], led_xy[:, 1], s=0.3, color="0.8")
        sc = ax.scatter(positions[rows, 0], positions[rows, 1], c=seeing[rows], s=14, cmap="viridis", vmin=0, vmax=vmax, marker="s")
        frac = float((seeing[rows] >= 3).mean()) if rows.any() else float("nan")
        ax.set_title(f"{label}, ball at {z:g} m: ≥ 3 views see LEDs at {100 * frac:.0f} % of poses", fontsize=9)
        ax.set_aspect("equal")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
    fig.colorbar(sc, ax=axes[0].tolist(), label="views seeing at least one LED (of 26)")
    fig.suptitle("Coverage of the room (top lens up, random yaw; grey: ceiling LEDs)")
    return _png_of(fig)


def _plot_innovations(runs: dict[str, np.ndarray]) -> bytes:
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(9, 4.2), layout="constrained")
    hi = 16.0
    bins = np.linspace(0.0, hi, 65)
    for k, (name, d2) in enumerate(runs.items()):
        d2 = d2[np.isfinite(d2)]
        mean = float(d2.mean()) if len(d2) else float("nan")
        ax.hist(np.minimum(d2, hi), bins=bins.tolist(), density=True, histtype="step", lw=1.3, color=f"C{k}", label=f"{name}: {len(d2):,} updates, mean {mean:.2f} (consistent: 2)")
    x = np.linspace(0.0, hi, 400)
    ax.plot(x, 0.5 * np.exp(-x / 2), "k--", lw=1.0, label="chi-square, 2 degrees of freedom")
    ax.set_yscale("log")
    ax.set_xlabel("normalised innovation squared d² = rᵀS⁻¹r (last bin: ≥ 16)")
    ax.set_ylabel("density")
    ax.set_title("Innovations of the SCAAT updates")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return _png_of(fig)


def _plot_coupon(result: dict[str, Any]) -> bytes:
    import matplotlib.pyplot as plt

    from .probe import coupon_holes

    holes = coupon_holes() * 1e3
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 3.8), layout="constrained", gridspec_kw={"width_ratios": [2.2, 1]})
    err = np.full(len(holes), np.nan)
    err[np.asarray(result["holes"]) - 1] = result["errors_mm"]
    sel = np.isfinite(err)
    a1.scatter(holes[~sel, 0], holes[~sel, 1], marker="x", color="k")
    sc = a1.scatter(holes[sel, 0], holes[sel, 1], c=err[sel], s=180, cmap="magma_r", vmin=0, edgecolors="k")
    for k in np.flatnonzero(sel):
        a1.annotate(f"{err[k]:.2f}", holes[k, :2], textcoords="offset points", xytext=(0, 11), ha="center", fontsize=7)
    fig.colorbar(sc, ax=a1, label="tip error after the 6-D fit (mm)")
    a1.set_aspect("equal")
    a1.set_ylim(-65, 65)
    a1.set_xlabel("coupon x (mm); ×: the mount, hole 14, not measured")
    a1.set_ylabel("coupon y (mm)")
    a1.set_title(f"mean {result['mean_error_mm']:.2f} mm, max {result['max_error_mm']:.2f} mm (paper: 0.5 mm mean)", fontsize=9)
    cases = [("calibrated", result), ("true offset", result["with_true_offset"]), ("one estimate", result["single_estimate"]), ("dwell avg", result["dwell_average"]), ("true poses", result["with_true_poses"])]
    a2.bar([c[0] for c in cases], [c[1]["mean_error_mm"] for c in cases], color="C0", label="mean")
    a2.scatter([c[0] for c in cases], [c[1]["max_error_mm"] for c in cases], color="C3", zorder=3, label="max")
    a2.axhline(0.5, color="k", ls="--", lw=0.8, label="paper: 0.5 mm mean")
    a2.set_ylabel("tip error (mm)")
    a2.tick_params(axis="x", labelsize=7, rotation=20)
    a2.set_title("what limits it", fontsize=9)
    a2.legend(fontsize=7)
    a2.grid(alpha=0.3, axis="y")
    return _png_of(fig)


def _plot_psd(report: dict[str, Any]) -> bytes:
    return _png_via_file(lambda path: analysis.write_psd_plot(report, path))


# --- the runs ----------------------------------------------------------------------------------


def _traj(run: Mapping[str, Any], key: str, qkey: str) -> Any:
    sel = np.asarray(run["ball"]) == 0
    return motion.Trajectory(np.asarray(run["t_s"], float)[sel], np.asarray(run[key], float)[sel], np.asarray(run[qkey], float)[sel])


def build_report(
    out_dir: str | os.PathLike[str],
    duration_s: float = DEFAULT_DURATION_S,
    seed: int = 1,
    coupon: bool = True,
    grid_step_m: float = 0.5,
    progress: bool | None = None,
    layout: str | os.PathLike[str] | None = None,
) -> dict[str, Any]:
    """Run everything (module doc), write ``out_dir/report.html`` and ``out_dir/report.json``
    atomically and return the report's data (``figures``: id → PNG bytes; ``comparison``,
    ``paths``, ``coupon``, ``coverage``, ``led_convergence``, ``html``, ``files``,
    ``wall_seconds``). ``progress``: a tqdm bar on stderr (``None``: when stderr is a terminal).
    ``layout``: a ceiling layout file; every run is on its ceiling (default: the built-in UNC lab)."""
    from tqdm import tqdm

    from . import lab as lab_mod
    from . import plots_run
    from .commands import demo
    from .commands.lab import HEIGHTS_M, MARGIN_M
    from .commands.simulate import jsonable, run_path
    from .fileio import write_text_atomic

    started = time.perf_counter()
    if not (math.isfinite(duration_s) and duration_s > 0):
        raise ValueError(f"duration_s: must be a finite number > 0, got {duration_s}")
    layout = os.fspath(layout) if layout is not None else None
    ceiling = lab_mod.Ceiling.from_file(layout) if layout is not None else None  # errors name the file, before any run
    steps = ["walk", "LED convergence", "stationary", "coverage"] + (["coupon"] if coupon else []) + ["figures"]
    bar = tqdm(total=len(steps), desc="hiball report", unit="step", file=sys.stderr, disable=(not sys.stderr.isatty()) if progress is None else not progress)
    figures: dict[str, bytes] = {}
    data: dict[str, Any] = {}
    try:
        with tempfile.TemporaryDirectory() as tmp:
            bar.set_postfix_str("walk")
            walk, walk_run, walk_lab = run_path("walk", duration_s, seed, layout=layout, ceiling=ceiling)
            learned = os.path.join(tmp, "walk-leds.json")
            write_text_atomic(learned, walk_run["led_database_json"])
            bar.update()
            bar.set_postfix_str("LED convergence")
            fresh, _ = lab_mod.build_lab(path="walk", duration_s=duration_s, seed=seed, ceiling=ceiling)
            conv = led_convergence(fresh, walk["duration_s"], seed)
            conv["identical_to_run"] = bool(np.array_equal(conv.pop("final_positions_m"), np.asarray(walk_run["led_positions_m"])))
            bar.update()
            bar.set_postfix_str("stationary")
            still, still_run, _ = run_path("stationary", duration_s, seed, led_database=learned, layout=layout, ceiling=ceiling)
            still["config"]["led_database"] = "learned by the walk"
            bar.update()
            bar.set_postfix_str("coverage")
            options = {"heights_m": list(HEIGHTS_M.values()), "grid_step_m": float(grid_step_m), "seed": int(seed), "inset_m": 0.0, "margin_m": MARGIN_M}
            cov_pos, _yaw, cov_counts = walk_lab.coverage(json.dumps(options))
            cov_pos, cov_counts = np.asarray(cov_pos), np.asarray(cov_counts)
            seeing = (cov_counts > 0).sum(axis=1)
            coverage = {
                "grid_step_m": float(grid_step_m),
                "poses": int(len(cov_pos)),
                "heights": {label: {"height_m": z, "fraction_at_least_3_views": float((seeing[np.isclose(cov_pos[:, 2], z)] >= 3).mean()), "views_seeing_median": float(np.median(seeing[np.isclose(cov_pos[:, 2], z)]))} for label, z in HEIGHTS_M.items()},
            }
            bar.update()
            coupon_result = None
            if coupon:
                from . import probe

                bar.set_postfix_str("coupon")
                coupon_result = probe.run_coupon(seed=seed, led_database=learned, ceiling=ceiling)
                coupon_result["config"]["led_database"] = "learned by the walk"
                bar.update()
            bar.set_postfix_str("figures")
            ws, ss = walk.pop("series"), still.pop("series")
            tag = f"walk, {walk['duration_s']:g} s"
            figures["position-error"] = _png_via_file(lambda p: plots_run.plot_position_error(ws, p, f"Position error against the simulator's truth — {tag}"))
            figures["orientation-error"] = _png_via_file(lambda p: plots_run.plot_orientation_error(ws, p, f"Orientation error against the simulator's truth — {tag}"))
            figures["stationary-error"] = _png_via_file(lambda p: plots_run.plot_position_error(ss, p, f"Position error, stationary, {still['duration_s']:g} s (LEDs as the walk learned them)"))
            psd_walk = analysis.analyze(_traj(walk_run, "position_m", "quat_xyzw"), _traj(walk_run, "true_position_m", "true_quat_xyzw"), stationary=False)
            psd_still = analysis.analyze(_traj(still_run, "position_m", "quat_xyzw"), _traj(still_run, "true_position_m", "true_quat_xyzw"), stationary=True)
            figures["noise-spectrum-walk"] = _plot_psd(psd_walk)
            figures["noise-spectrum-stationary"] = _plot_psd(psd_still)
            figures["led-convergence"] = _plot_convergence(conv)
            figures["led-error"] = _png_via_file(lambda p: plots_run.plot_led_error(ws, p, f"LED positions before and after autocalibration — {tag}"))
            figures["coverage"] = _plot_coverage(cov_pos, cov_counts, HEIGHTS_M, walk_lab.ceiling.positions()[:, :2])
            innov = {name: np.asarray(r.get("innovation_mahalanobis2", []), float) for name, r in (("walk", walk_run), ("stationary", still_run))}
            figures["innovations"] = _plot_innovations(innov)
            if coupon_result is not None:
                figures["coupon"] = _plot_coupon(coupon_result)
            figures["top-view"] = _png_via_file(lambda p: plots_run.plot_top_view(ws, p, f"Trajectory, top view — {tag}", walk_lab.ceiling.positions()[:, :2]))
            bar.update()
    finally:
        bar.close()
    results = {"walk": walk, "stationary": still}
    comparison = demo.comparison(results)
    nis = {}
    for name, d2 in innov.items():
        d2 = d2[np.isfinite(d2)]
        nis[name] = {"updates": int(len(d2)), "mean": float(d2.mean()) if len(d2) else float("nan"), "fraction_above_chi2_95": float((d2 > -2 * math.log(0.05)).mean()) if len(d2) else float("nan")}
    if coupon_result is not None:
        at = next((i for i, r in enumerate(comparison) if r["quantity"] == "lost lock"), len(comparison))
        comparison.insert(
            at,
            {"quantity": "absolute error, coupon", "paper": "0.5 mm mean (§6.1.3)", "ours": f"{coupon_result['mean_error_mm']:.2f} mm mean, {coupon_result['max_error_mm']:.2f} mm max", "note": f"probe tip in the coupon's 26 dimples after the 6-D fit to its ideal holes; one estimate per press: {coupon_result['single_estimate']['mean_error_mm']:.2f} mm mean; pivot residual {coupon_result['pivot']['pivot_residual_rms_mm']:.2f} mm RMS"},
        )
    comparison.append({"quantity": "innovations", "paper": "", "ours": f"mean d² {nis['walk']['mean']:.2f} walk, {nis['stationary']['mean']:.2f} still", "note": "normalised innovation squared of the fused measurements; a consistent filter gives 2 (chi-square, 2 dof); below 2: the filter predicts more error than there is"})
    data = {
        "identity": json.loads(_hiball_identity(walk_lab.ceiling, int(seed))),
        "seed": int(seed),
        "duration_s": float(duration_s),
        "layout": layout,
        "ceiling": {"name": walk_lab.ceiling.name, "layout_digest": walk["config"]["layout_digest"]},
        "comparison": comparison,
        "per_path": demo.per_path_rows(results),
        "paths": results,
        "coupon": coupon_result,
        "coverage": coverage,
        "led_convergence": {k: v for k, v in conv.items()},
        "innovations": nis,
        "noise_spectra": {"walk": {k: v for k, v in psd_walk.items() if k != "psd"}, "stationary": {k: v for k, v in psd_still.items() if k != "psd"}},
    }
    data["wall_seconds"] = time.perf_counter() - started
    page = render_html(data, figures)
    # Only now is the folder made (an interrupted report leaves no empty folder), and the two
    # files are written as one set (fileio.begin_output_set): its manifest.json says they come
    # from one finished run.
    from .fileio import MANIFEST, begin_output_set, finish_output_set

    names = ["report.html", "report.json"]
    run_id = begin_output_set(out_dir, names)
    files = {"html": os.path.join(os.fspath(out_dir), "report.html"), "json": os.path.join(os.fspath(out_dir), "report.json")}
    write_text_atomic(files["html"], page)
    write_text_atomic(files["json"], json.dumps(jsonable(data), indent=1, allow_nan=False) + "\n")
    finish_output_set(out_dir, run_id, names)
    files["manifest"] = os.path.join(os.fspath(out_dir), MANIFEST)
    data.update(figures=figures, html=page, files=files)
    return data


# --- HTML --------------------------------------------------------------------------------------


_CSS = """
body { font-family: system-ui, sans-serif; max-width: 1100px; margin: 2em auto; padding: 0 1em; color: #222; }
h1 { font-size: 1.6em; } h2 { font-size: 1.25em; margin-top: 2em; border-bottom: 1px solid #ddd; }
table { border-collapse: collapse; font-size: 0.9em; margin: 1em 0; }
th, td { border: 1px solid #ccc; padding: 0.3em 0.6em; text-align: left; vertical-align: top; }
th { background: #f3f3f3; } td.note { color: #555; font-size: 0.92em; }
figure { margin: 1.5em 0; } figure img { max-width: 100%; border: 1px solid #eee; }
figcaption { font-size: 0.9em; color: #444; margin-top: 0.3em; }
"""


def _table(rows: list[dict[str, str]], table_id: str) -> str:
    if not rows:
        return ""
    keys = list(rows[0])
    head = "".join(f"<th>{html.escape(k)}</th>" for k in keys)
    note = ' class="note"'
    body = "".join("<tr>" + "".join(f"<td{note if k == 'note' else ''}>{html.escape(str(r[k]))}</td>" for k in keys) + "</tr>" for r in rows)
    return f'<table id="{table_id}"><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>'


def render_html(data: dict[str, Any], figures: dict[str, bytes]) -> str:
    """The report page: the comparison table, the per-path table, then every figure of
    :data:`FIGURES` that was made, each a ``<figure id=...>`` with an embedded PNG."""
    from . import __version__

    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        f"<title>hiball report, seed {data['seed']}</title>",
        # What the page belongs to: the ceiling's layout digest, the simulated seed, the software.
        f'<meta name="hiball-identity" content="{html.escape(json.dumps(data.get("identity"), sort_keys=True))}">',
        f"<style>{_CSS}</style></head><body>",
        "<h1>HiBall tracker in the simulated lab</h1>",
        f"<p>hiball {html.escape(__version__)}, seed {data['seed']}, {data['duration_s']:g} simulated seconds per path, "
        f"report made in {data['wall_seconds']:.1f} s. Errors are against the simulator's truth. The paper: Welch et al., "
        "“High-Performance Wide-Area Optical Tracking: The HiBall Tracking System”, <i>Presence</i> 10(1), 2001.</p>",
        "<h2>Ours beside the paper</h2>",
        _table(data["comparison"], "comparison"),
        "<h2>Per path</h2>",
        _table(data["per_path"], "per-path"),
    ]
    c = data.get("coupon")
    if c is not None:
        rows = [
            {"case": "calibrated tip offset (the result)", "mean mm": f"{c['mean_error_mm']:.3f}", "max mm": f"{c['max_error_mm']:.3f}"},
            {"case": "true tip offset", "mean mm": f"{c['with_true_offset']['mean_error_mm']:.3f}", "max mm": f"{c['with_true_offset']['max_error_mm']:.3f}"},
            {"case": "one estimate per press", "mean mm": f"{c['single_estimate']['mean_error_mm']:.3f}", "max mm": f"{c['single_estimate']['max_error_mm']:.3f}"},
            {"case": "dwell average", "mean mm": f"{c['dwell_average']['mean_error_mm']:.3f}", "max mm": f"{c['dwell_average']['max_error_mm']:.3f}"},
            {"case": "true poses (tip play only)", "mean mm": f"{c['with_true_poses']['mean_error_mm']:.3f}", "max mm": f"{c['with_true_poses']['max_error_mm']:.3f}"},
        ]
        parts += [
            "<h2>The coupon experiment (§6.1.3)</h2>",
            f"<p>Pivot calibration in hole {c['pivot']['hole']}: {c['pivot']['poses']:,} poses, residual {c['pivot']['pivot_residual_rms_mm']:.3f} mm RMS, "
            f"tip offset error {c['pivot']['tip_offset_error_mm']:.3f} mm against the truth. {c['session']['presses']} dimples, presses of {c['config']['hold_s']:g} s.</p>",
            _table(rows, "coupon"),
        ]
    conv = data["led_convergence"]
    parts.append(f"<p>The stepped walk behind the convergence figure {'is' if conv.get('identical_to_run') else 'is NOT'} the same run as the walk (same final LED map).</p>")
    parts.append("<h2>Figures</h2>")
    for fig_id, caption in FIGURES:
        png = figures.get(fig_id)
        if png is None:
            continue
        b64 = base64.b64encode(png).decode("ascii")
        parts.append(f'<figure id="{fig_id}"><img alt="{html.escape(caption)}" src="data:image/png;base64,{b64}"><figcaption>{html.escape(caption)}</figcaption></figure>')
    parts.append("</body></html>")
    return "\n".join(parts) + "\n"
