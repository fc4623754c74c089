"""Plots of a tracking run (matplotlib, Agg backend — no display needed).

Each function takes the ``series`` dict of :func:`hiball.metrics.summarize` and a file name,
writes one PNG and returns its path. :func:`write_run_plots` writes them all.

Example::

    from hiball import lab, metrics, plots_run
    the_lab, info = lab.build_lab(path="walk", duration_s=10.0, seed=1)
    run = lab.simulate(the_lab, duration_s=10.0)
    s = metrics.summarize(run, the_lab, path_is_stationary=False)
    plots_run.write_run_plots(s["series"], "plots", prefix="walk-", ceiling_xy=the_lab.ceiling.positions()[:, :2])
"""

from __future__ import annotations

import os
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from . import fileio, metrics  # noqa: E402

__all__ = [
    "plot_led_error",
    "plot_noise_spectrum",
    "plot_orientation_error",
    "plot_position_error",
    "plot_top_view",
    "write_run_plots",
]

AXES = ("x", "y", "z")


def _save(fig: Any, path: str) -> str:
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    try:
        fileio.save_figure(fig, path, dpi=110)
    finally:
        plt.close(fig)
    return path


def _settle_line(ax: Any, s: dict[str, Any]) -> None:
    t0 = s["t_s"][0]
    ax.axvline(t0 + s["settle_s"], color="0.6", lw=0.8, ls="--", label="figures\nstart here")


def plot_position_error(s: dict[str, Any], path: str, title: str = "") -> str:
    """Position error (estimate − truth) over time, per axis and its length, mm."""
    fig, ax = plt.subplots(figsize=(9, 4.2), layout="constrained")
    t = s["t_s"]
    for a, name in enumerate(AXES):
        ax.plot(t, s["position_error_xyz_mm"][:, a], lw=0.6, label=f"{name}")
    ax.plot(t, s["position_error_mm"], color="k", lw=0.9, label="|error|")
    _settle_line(ax, s)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("position error (mm)")
    ax.set_title(title or "Position error against the simulator's truth")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize=8)
    return _save(fig, path)


def plot_orientation_error(s: dict[str, Any], path: str, title: str = "") -> str:
    """Orientation error (geodesic angle) over time, degrees."""
    fig, ax = plt.subplots(figsize=(9, 4.2), layout="constrained")
    ax.plot(s["t_s"], s["orientation_error_deg"], color="C3", lw=0.7, label="geodesic angle")
    _settle_line(ax, s)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("orientation error (deg)")
    ax.set_ylim(bottom=0)
    ax.set_title(title or "Orientation error against the simulator's truth")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize=8)
    return _save(fig, path)


def _psd(x: np.ndarray, rate_hz: float, seg: int) -> tuple[np.ndarray, np.ndarray]:
    """One-sided power spectral density by Welch's method (Hann window, 50 % overlap)."""
    w = np.hanning(seg)
    step = seg // 2
    starts = range(0, len(x) - seg + 1, step)
    acc = np.zeros(seg // 2 + 1)
    n = 0
    for i in starts:
        y = x[i : i + seg]
        y = (y - y.mean()) * w
        acc += np.abs(np.fft.rfft(y)) ** 2
        n += 1
    psd = acc / max(n, 1) / (rate_hz * np.sum(w * w))
    psd[1:-1] *= 2.0
    return np.fft.rfftfreq(seg, 1.0 / rate_hz), psd


def plot_noise_spectrum(s: dict[str, Any], path: str, title: str = "") -> str | None:
    """Spectrum of the position error (Welch's method on the error resampled at the mean
    estimate rate), with the 2 Hz line that separates motion from noise (§6.1.2). Returns
    ``None`` (no file) when the run is too short for a spectrum."""
    t = s["t_s"]
    keep = t >= t[0] + s["settle_s"]
    t = t[keep]
    if len(t) < 256:
        return None
    e = s["position_error_xyz_mm"][keep]
    rate = (len(t) - 1) / (t[-1] - t[0])
    grid = np.linspace(t[0], t[-1], len(t))
    seg = int(min(len(t), 2 ** int(np.floor(np.log2(max(rate * 8.0, 256))))))  # ~8 s segments: 0.125 Hz bins
    fig, ax = plt.subplots(figsize=(9, 4.2), layout="constrained")
    for a, name in enumerate(AXES):
        f, p = _psd(np.interp(grid, t, e[:, a]), rate, seg)
        ax.loglog(f[1:], p[1:], lw=0.7, label=name)
    ax.axvline(metrics.HIGHPASS_CUTOFF_HZ, color="k", lw=0.8, ls="--", label="2 Hz: motion below, noise above (§6.1.2)")
    ax.set_xlabel("frequency (Hz)")
    ax.set_ylabel("PSD of position error (mm²/Hz)")
    ax.set_title(title or "Spectrum of the position error")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    return _save(fig, path)


def plot_led_error(s: dict[str, Any], path: str, title: str = "", min_updates: int = metrics.MIN_LED_UPDATES) -> str:
    """Histogram of the LEDs' 3-D position error before (design positions) and after the run
    (autocalibration), over LEDs measured at least ``min_updates`` times."""
    sel = s["led_measured"] >= min_updates
    fig, ax = plt.subplots(figsize=(7.5, 4.2), layout="constrained")
    if sel.any():
        a, b = s["led_initial_error_mm"][sel], s["led_final_error_mm"][sel]
        c = s.get("led_final_error_rigid_mm", np.full(len(sel), np.nan))[sel]
        hi = float(max(a.max(), b.max()))
        bins = np.linspace(0.0, hi * 1.02 + 1e-9, 50)

        def rms(v: np.ndarray) -> float:
            return float(np.sqrt(np.mean(v * v)))

        ax.hist(a, bins=bins.tolist(), alpha=0.55, label=f"initial (design): RMS {rms(a):.2f} mm")
        ax.hist(b, bins=bins.tolist(), alpha=0.55, label=f"final (autocalibrated): RMS {rms(b):.2f} mm")
        if np.all(np.isfinite(c)):
            ax.hist(c, bins=bins.tolist(), histtype="step", color="k", lw=1.0, label=f"final after best-fit rigid motion of the map: RMS {rms(c):.2f} mm")
        ax.legend(fontsize=8)
    else:
        ax.text(0.5, 0.5, f"no LED measured {min_updates} times", ha="center", va="center", transform=ax.transAxes)
    ax.set_xlabel("LED position error |estimate − truth| (mm)")
    ax.set_ylabel(f"LEDs (measured ≥ {min_updates} times: {int(sel.sum())})")
    ax.set_title(title or "LED positions before and after autocalibration (§5.4)")
    ax.grid(alpha=0.3)
    return _save(fig, path)


def plot_top_view(s: dict[str, Any], path: str, title: str = "", ceiling_xy: np.ndarray | None = None) -> str:
    """Top view: the true path and the estimates under the ceiling's LEDs (left), and a close
    view around one moment in the middle of the run, where millimetres show (right)."""
    pt, pe, t = s["true_position_m"], s["position_m"], s["t_s"]
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 5), layout="constrained")
    if ceiling_xy is not None:
        a1.scatter(ceiling_xy[:, 0], ceiling_xy[:, 1], s=0.3, color="0.8", label="ceiling LEDs")
    a1.plot(pt[:, 0], pt[:, 1], color="k", lw=1.2, label="truth")
    a1.plot(pe[:, 0], pe[:, 1], color="C1", lw=0.6, ls="--", label="estimate")
    a1.plot(pt[:1, 0], pt[:1, 1], "go", ms=5, label="start")
    a1.set_aspect("equal")
    a1.set_xlabel("x (m)")
    a1.set_ylabel("y (m)")
    a1.set_title("whole run")
    a1.legend(fontsize=8, loc="best")
    # Close view: 0.25 s around the middle, in mm relative to the truth's position there.
    mid = len(t) // 2
    win = (t >= t[mid] - 0.125) & (t <= t[mid] + 0.125)
    c = pt[mid, :2]
    a2.plot((pt[win, 0] - c[0]) * 1e3, (pt[win, 1] - c[1]) * 1e3, color="k", lw=1.2, label="truth")
    a2.plot((pe[win, 0] - c[0]) * 1e3, (pe[win, 1] - c[1]) * 1e3, ".", color="C1", ms=2, label=f"estimates ({int(win.sum())})")
    a2.set_aspect("equal", adjustable="datalim")
    a2.set_xlabel("x − x₀ (mm)")
    a2.set_ylabel("y − y₀ (mm)")
    a2.set_title(f"close view: 0.25 s around t = {t[mid]:.2f} s")
    a2.grid(alpha=0.3)
    a2.legend(fontsize=8)
    fig.suptitle(title or "Trajectory, top view")
    return _save(fig, path)


def write_run_plots(s: dict[str, Any], out_dir: str, prefix: str = "", label: str = "", ceiling_xy: np.ndarray | None = None) -> list[str]:
    """All run plots into ``out_dir`` as ``{prefix}position-error.png``,
    ``{prefix}orientation-error.png``, ``{prefix}noise-spectrum.png``, ``{prefix}led-error.png``
    and ``{prefix}top-view.png``. Returns the paths written."""

    def j(name: str) -> str:
        return os.path.join(out_dir, f"{prefix}{name}.png")

    tag = f" — {label}" if label else ""
    files = [
        plot_position_error(s, j("position-error"), f"Position error against the simulator's truth{tag}"),
        plot_orientation_error(s, j("orientation-error"), f"Orientation error against the simulator's truth{tag}"),
        plot_noise_spectrum(s, j("noise-spectrum"), f"Spectrum of the position error{tag}"),
        plot_led_error(s, j("led-error"), f"LED positions before and after autocalibration{tag}"),
        plot_top_view(s, j("top-view"), f"Trajectory, top view{tag}", ceiling_xy),
    ]
    return [f for f in files if f is not None]
