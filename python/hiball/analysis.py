"""Noise analysis of a tracker's estimates (paper §6.1.2), for recorded or simulated TUM files.

Three figures, the paper's:

* **Stationary standard deviation** — "the standard deviation of the estimates when a HiBall is
  held stationary": :func:`hiball.metrics.noise_stationary` (per axis, RMS over axes; mm, deg).
* **2 Hz high-pass while moving** — "almost all of the signal resulting from normal human motion
  is at frequencies below 2 Hz... we use a high-pass filter on the pose estimates, and assume the
  output is noise": :func:`hiball.metrics.noise_moving` (reference: the truth when given — then
  the series is the tracking error — otherwise the low-passed estimate, the paper's way).
* **Power spectral density by Welch's method** (Welch 1967, the paper's high-pass reference) of
  the noise series per axis: position in mm²/Hz, orientation in deg²/Hz (one-sided, so the
  integral over frequency is the variance). The series is the tracking error when the truth is
  given, otherwise the estimate minus its mean (stationary) or minus its 2 Hz low-pass (moving).
  Estimates come at irregular times; for Welch they are resampled by linear interpolation on a
  uniform grid at their mean rate (interpolation averages neighbours, which lowers white noise
  near the Nyquist frequency; the high-pass figure above is computed at the sample times and
  has no such bias).

Example::

    from hiball import analysis, motion
    report = analysis.analyze(motion.read_tum("run/estimate.tum"), motion.read_tum("run/truth.tum"))
    print(report["noise_position_std_mm"], report["psd"]["f_hz"][:3])
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from . import metrics

__all__ = ["analyze", "is_stationary", "noise_series", "psd_welch", "write_psd_plot"]

#: Welch segment length, seconds (chosen: 0.25 Hz resolution, well below the 2 Hz cut, while a
#: 20 s run still averages ~20 half-overlapping segments).
SEGMENT_S = 4.0
#: A record whose motion below the cut spans less than this counts as stationary (chosen: a
#: still ball's estimates wander by the tracker's low-frequency error — in simulation about
#: 2 mm RMS and 0.1° over 20 s, while a moving person covers metres and tens of degrees; 5 mm
#: and 0.5° sit between). Pass ``stationary`` to :func:`analyze` to decide yourself.
STATIONARY_SPAN_M = 5e-3
STATIONARY_SPAN_RAD = math.radians(0.5)


def _arrays(traj: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    t = np.asarray(traj.t, float)
    return t, np.asarray(traj.pos, float), np.asarray(traj.quat_xyzw, float)


def _at(traj: Any, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    p, q = traj.pose_at(t)
    return np.asarray(p, float), np.asarray(q, float)


def is_stationary(t: np.ndarray, p: np.ndarray, q: np.ndarray, cutoff_hz: float = metrics.HIGHPASS_CUTOFF_HZ) -> bool:
    """Whether a pose series holds still: its content below ``cutoff_hz`` spans less than
    :data:`STATIONARY_SPAN_M` and :data:`STATIONARY_SPAN_RAD` (a truth series that does not move
    at all passes trivially)."""
    if np.ptp(p, axis=0).max() == 0 and np.ptp(q, axis=0).max() == 0:
        return True
    if len(t) < 16:
        return False
    low_p = p - metrics.highpass_residual(t, p, cutoff_hz)[0]
    rv = metrics.quat_to_rotvec(metrics.quat_mul(metrics.quat_conj(np.broadcast_to(q[0], q.shape)), q))
    low_r = rv - metrics.highpass_residual(t, rv, cutoff_hz)[0]
    return bool(np.ptp(low_p, axis=0).max() < STATIONARY_SPAN_M and np.ptp(low_r, axis=0).max() < STATIONARY_SPAN_RAD)


def noise_series(
    t: np.ndarray, p: np.ndarray, q: np.ndarray, p_ref: np.ndarray | None, q_ref: np.ndarray | None, stationary: bool,
    cutoff_hz: float = metrics.HIGHPASS_CUTOFF_HZ,
) -> tuple[np.ndarray, np.ndarray]:
    """The series whose spectrum is the noise's (module doc): ``(position (N, 3) m, rotation
    vector (N, 3) rad)``."""
    if p_ref is not None and q_ref is not None:
        return p - p_ref, metrics.quat_to_rotvec(metrics.quat_mul(metrics.quat_conj(q_ref), q))
    rv = metrics.quat_to_rotvec(metrics.quat_mul(metrics.quat_conj(np.broadcast_to(q[0], q.shape)), q))
    if stationary:
        return p - p.mean(axis=0), rv - rv.mean(axis=0)
    return metrics.highpass_residual(t, p, cutoff_hz)[0], metrics.highpass_residual(t, rv, cutoff_hz)[0]


def psd_welch(t: np.ndarray, x: np.ndarray, segment_s: float = SEGMENT_S) -> tuple[np.ndarray, np.ndarray, float]:
    """One-sided PSD of irregularly timed samples ``x`` (N, D) by Welch's method
    (``scipy.signal.welch``, Hann window, half overlap, mean removed per segment) after linear
    resampling at the mean rate. Returns ``(f_hz (F,), psd (F, D) per Hz, rate_hz)``."""
    from scipy.signal import welch

    t = np.asarray(t, float)
    x = np.asarray(x, float)
    if len(t) < 16 or not np.all(np.diff(t) > 0):
        raise ValueError(f"a spectrum needs at least 16 samples at strictly increasing times (got {len(t)})")
    rate = (len(t) - 1) / (t[-1] - t[0])
    grid = np.linspace(t[0], t[-1], len(t))
    xs = np.stack([np.interp(grid, t, x[:, a]) for a in range(x.shape[1])], axis=1)
    nperseg = int(min(len(t), max(16, round(segment_s * rate))))
    f, pxx = welch(xs, fs=rate, nperseg=nperseg, axis=0, detrend="constant")
    return f, pxx, float(rate)


def analyze(
    estimate: Any,
    truth: Any | None = None,
    stationary: bool | None = None,
    cutoff_hz: float = metrics.HIGHPASS_CUTOFF_HZ,
    edge_s: float = 1.0,
    settle_s: float = 1.0,
    segment_s: float = SEGMENT_S,
) -> dict[str, Any]:
    """Noise figures of an estimate trajectory (and the truth, when known, read at the
    estimates' times). ``stationary`` defaults to :func:`is_stationary` of the truth (or of the
    estimate without truth). The first ``settle_s`` (filter convergence) is left out; for the
    high-pass also ``edge_s`` at each end (see :mod:`hiball.metrics`). Returns a JSON-ready dict;
    the spectrum is under ``"psd"`` (``f_hz``, ``position_mm2_per_hz`` (F, 3),
    ``orientation_deg2_per_hz`` (F, 3))."""
    t, p, q = _arrays(estimate)
    if len(t) < 16:
        raise ValueError(f"the estimate has {len(t)} poses; the analysis needs at least 16")
    span = float(t[-1] - t[0])
    settle, edge = metrics.windows(span, settle_s, edge_s)
    keep = t >= t[0] + settle
    t, p, q = t[keep], p[keep], q[keep]
    pr: np.ndarray | None = None
    qr: np.ndarray | None = None
    if truth is not None:
        pr, qr = _at(truth, t)
    if stationary is None:
        stationary = is_stationary(t, pr, qr, cutoff_hz) if pr is not None and qr is not None else is_stationary(t, p, q, cutoff_hz)
    out: dict[str, Any] = {"samples": int(len(t)), "duration_s": float(t[-1] - t[0]), "settle_s": settle, "stationary": bool(stationary), "truth": truth is not None}
    out["rate_hz"] = float((len(t) - 1) / (t[-1] - t[0]))
    # The plain standard deviation, position and orientation against the same reference: with
    # the truth, of the tracking error (both); without, of the estimates themselves, which is
    # noise only when the ball holds still (on a moving record it would be the motion).
    if pr is not None or stationary:
        st = metrics.noise_stationary(p - pr if pr is not None else p, q, qr)
        out["stationary_std_position_mm"] = st["position_std_mm"]
        out["stationary_std_orientation_deg"] = st["orientation_std_deg"]
        out["stationary_std_position_mm_per_axis"] = st["position_std_mm_per_axis"]
        out["stationary_std_orientation_deg_per_axis"] = st["orientation_std_deg_per_axis"]
        out["stationary_std_of"] = "tracking error" if pr is not None else "estimates"
    else:
        out["stationary_std_position_mm"] = out["stationary_std_orientation_deg"] = float("nan")
        out["stationary_std_of"] = "not applicable: the ball moves and there is no truth (the std would be the motion)"
    if span - settle - 2 * edge >= 2.0 / cutoff_hz:
        hp = metrics.noise_moving(t, p, q, pr, qr, cutoff_hz, edge)
        out["highpass_position_mm"] = hp["position_std_mm"]
        out["highpass_orientation_deg"] = hp["orientation_std_deg"]
        out["highpass_position_mm_per_axis"] = hp["position_std_mm_per_axis"]
        out["highpass_orientation_deg_per_axis"] = hp["orientation_std_deg_per_axis"]
        out["highpass_method"] = hp["method"]
    else:
        out["highpass_position_mm"] = out["highpass_orientation_deg"] = float("nan")
        out["highpass_method"] = f"record too short for the {cutoff_hz:g} Hz high-pass"
    # The figure that applies (§6.1.2): the plain std when still, the high-pass while moving.
    out["noise_position_std_mm"] = out["stationary_std_position_mm"] if stationary else out["highpass_position_mm"]
    out["noise_orientation_std_deg"] = out["stationary_std_orientation_deg"] if stationary else out["highpass_orientation_deg"]
    if pr is not None and qr is not None:
        out["position_rmse_mm"] = float(np.sqrt(np.mean(metrics.position_error_m(p, pr) ** 2)) * 1e3)
        out["orientation_rmse_deg"] = math.degrees(float(np.sqrt(np.mean(metrics.orientation_error_rad(q, qr) ** 2))))
    xp, xr = noise_series(t, p, q, pr, qr, bool(stationary), cutoff_hz)
    f, pp, _ = psd_welch(t, xp * 1e3, segment_s)
    _, pq, _ = psd_welch(t, np.degrees(xr), segment_s)
    above = f >= cutoff_hz
    out["psd_position_mm2_per_hz_above_cutoff"] = float(pp[above].mean()) if above.any() else float("nan")
    out["psd_orientation_deg2_per_hz_above_cutoff"] = float(pq[above].mean()) if above.any() else float("nan")
    out["psd"] = {"f_hz": f, "position_mm2_per_hz": pp, "orientation_deg2_per_hz": pq, "series": "tracking error" if pr is not None else ("estimate minus mean" if stationary else f"estimate above {cutoff_hz:g} Hz")}
    return out


def write_psd_plot(report: dict[str, Any], path: str) -> None:
    """Write the PSD of :func:`analyze`'s report as a PNG (log-log, one line per axis)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    psd = report["psd"]
    f = np.asarray(psd["f_hz"])
    nz = f > 0
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for ax, key, unit in ((axes[0], "position_mm2_per_hz", "mm²/Hz"), (axes[1], "orientation_deg2_per_hz", "deg²/Hz")):
        data = np.asarray(psd[key])
        for a, name in enumerate("xyz"):
            ax.loglog(f[nz], data[nz, a], label=name)
        ax.axvline(2.0, color="grey", ls="--", lw=0.8)
        ax.set_xlabel("frequency, Hz")
        ax.set_ylabel(unit)
        ax.set_title(f"{'position' if 'position' in key else 'orientation'} ({psd['series']})")
        ax.legend()
    fig.tight_layout()
    from .fileio import save_figure

    save_figure(fig, path, dpi=100)
    plt.close(fig)
