"""Scoring a tracking run against the simulator's truth (paper §6.1.2, §6.2.2).

Every function takes plain numpy arrays: times in seconds, positions in metres, unit Hamilton
quaternions ``x y z w`` (w last), poses ``world_from_ball``. Reported figures are in mm and
degrees (the units the paper quotes).

The figures, each defined exactly:

* **Position error** ``e_k = |p_est,k - p_true,k|``; RMSE ``sqrt(mean e_k^2)``, peak ``max e_k``.
* **Orientation error** the geodesic angle ``theta_k = 2 atan2(|v|, |w|)`` of
  ``q_true,k^-1 q_est,k = (v, w)``; RMSE and peak as for position.
* **Error metric (§6.2.2)** ``P`` points fixed in the ball frame, "arrayed around the user in a
  fixed configuration" (default: the 8 corners of a cube centred on the ball, each
  ``point_distance_m`` = 1 m from the centre — chosen because at 1 m an orientation error of
  1 mrad (0.057 deg) moves a point 1 mm, so the paper's noise of 0.2 mm and 0.03 deg
  (0.52 mrad) weigh about equally). For estimate ``k`` and point ``j``,
  ``d_kj = |T_est,k c_j - T_true,k c_j|``. The paper's two run metrics: ``error_metric_rss =
  sqrt(sum_k sum_j d_kj^2)`` (it grows with the number of estimates, so it compares runs of the
  same length and rate only) and ``error_metric_peak = max_kj d_kj``; both in mm. Easier to read:
  ``error_metric_rms = sqrt(mean_kj d_kj^2)``, the RMS point distance, in mm. The paper's
  per-estimate figure is the sum over points ``s_k = sum_j d_kj``; its mean and peak are given too.
* **Noise while moving (§6.1.2)** "almost all of the signal resulting from normal human motion
  is at frequencies below 2 Hz": the estimates' content above 2 Hz is the noise. See
  :func:`highpass_residual` for the filtering of irregularly timed estimates and
  :func:`noise_moving` for the reference used for orientation.
* **Noise when stationary (§6.1.2)** the plain standard deviation of the estimates.
  Both noise figures are per axis, combined as the RMS over the three axes of the per-axis
  standard deviations, ``sqrt((s_x^2 + s_y^2 + s_z^2) / 3)`` — the typical single-axis figure.
* **LED calibration (§5.4)** the RMS over LEDs of the 3-D error length ``|l_est - l_true|``
  (``sqrt(mean |e|^2)``; for normal error of ``sigma`` per axis that is ``sqrt(3) sigma``),
  initially (the design positions) and after the run (the LED database), over the LEDs measured
  (successfully fused) at least 50 times and over all measured LEDs; and, for the LEDs measured
  at least 50 times, the same after the best-fit rigid motion of the map onto the truth
  (:func:`rigid_fit`), which separates the map's shape from its drift as a whole.

Time windows: the first second of a run is the filter's convergence from its stated initial
error and is left out of every pose figure (``settle_s``); the noise filter's first and last
second (``edge_s``) are left out as well, because a zero-phase filter's output near the ends of
a record depends on how the record is extended. Runs shorter than 4 s shrink both to a quarter of
what is available, so that short runs still give figures.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any, cast

import numpy as np

from .motion import filtfilt
from .types import ErrorMetric, RunSummary, SimulationRun

__all__ = [
    "DEFAULT_POINT_DISTANCE_M",
    "HIGHPASS_CUTOFF_HZ",
    "cube_points",
    "error_metric",
    "error_metric_distances",
    "highpass_residual",
    "led_calibration",
    "noise_moving",
    "noise_stationary",
    "orientation_error_rad",
    "position_error_m",
    "quat_conj",
    "quat_mul",
    "quat_rotate",
    "quat_to_rotvec",
    "rigid_fit",
    "rotvec_to_quat",
    "summarize",
    "windows",
]

#: Distance of the error-metric points from the ball centre, metres (chosen, see module doc).
DEFAULT_POINT_DISTANCE_M = 1.0
#: Noise is what lies above this frequency (§6.1.2), Hz.
HIGHPASS_CUTOFF_HZ = 2.0
#: Butterworth order of the zero-phase low-pass whose complement is the high-pass (4, as the
#: path preprocessing uses; applied forward and backward its magnitude is |H|^2).
FILTER_ORDER = 4
#: LEDs measured at least this many times count as calibrated (the acceptance criterion).
MIN_LED_UPDATES = 50


# --- quaternions: written once, in :mod:`hiball.quat` (re-exported here) ---------------------

from .quat import quat_conj, quat_mul, quat_rotate, quat_to_rotvec, rotvec_to_quat  # noqa: E402


# --- pose errors ---------------------------------------------------------------------------------


def position_error_m(p_est: np.ndarray, p_true: np.ndarray) -> np.ndarray:
    """Euclidean position error per estimate, metres, shape (N,)."""
    result: np.ndarray = np.linalg.norm(np.asarray(p_est, float) - np.asarray(p_true, float), axis=-1)
    return result


def orientation_error_rad(q_est: np.ndarray, q_true: np.ndarray) -> np.ndarray:
    """Geodesic angle between estimated and true orientation per estimate, radians in
    ``[0, pi]``: ``2 atan2(|v|, |w|)`` of ``q_true^-1 q_est`` (stable near zero, unlike acos)."""
    d = quat_mul(quat_conj(q_true), q_est)
    result: np.ndarray = 2.0 * np.arctan2(np.linalg.norm(d[..., :3], axis=-1), np.abs(d[..., 3]))
    return result


def cube_points(distance_m: float = DEFAULT_POINT_DISTANCE_M) -> np.ndarray:
    """The 8 corners of a cube centred on the ball, each ``distance_m`` from its centre, in
    the ball frame: (8, 3) metres."""
    if not (math.isfinite(distance_m) and distance_m > 0.0):
        raise ValueError(f"point distance must be finite and > 0 m, got {distance_m}")
    s = distance_m / math.sqrt(3.0)
    return np.array([[x, y, z] for x in (-s, s) for y in (-s, s) for z in (-s, s)], dtype=float)


def error_metric_distances(
    p_est: np.ndarray, q_est: np.ndarray, p_true: np.ndarray, q_true: np.ndarray, points_in_ball: np.ndarray
) -> np.ndarray:
    """``d_kj = |T_est,k c_j - T_true,k c_j|`` (§6.2.2) for estimates ``k`` and points ``c_j``
    fixed in the ball frame: (N, P) metres."""
    c = np.asarray(points_in_ball, dtype=float)[None, :, :]
    qe = np.asarray(q_est, float)[:, None, :]
    qt = np.asarray(q_true, float)[:, None, :]
    est = quat_rotate(qe, c) + np.asarray(p_est, float)[:, None, :]
    tru = quat_rotate(qt, c) + np.asarray(p_true, float)[:, None, :]
    result: np.ndarray = np.linalg.norm(est - tru, axis=-1)
    return result


def error_metric(
    p_est: np.ndarray,
    q_est: np.ndarray,
    p_true: np.ndarray,
    q_true: np.ndarray,
    point_distance_m: float = DEFAULT_POINT_DISTANCE_M,
    points_in_ball: np.ndarray | None = None,
) -> ErrorMetric:
    """The §6.2.2 error metric over a run (see the module doc), in mm: ``rss`` =
    ``sqrt(sum_kj d_kj^2)``, ``peak`` = ``max_kj d_kj``, ``rms`` = ``sqrt(mean_kj d_kj^2)``,
    ``sum_mean`` / ``sum_peak`` = mean / peak over estimates of ``sum_j d_kj``. Points default
    to :func:`cube_points` at ``point_distance_m``."""
    pts = cube_points(point_distance_m) if points_in_ball is None else np.asarray(points_in_ball, float)
    d = error_metric_distances(p_est, q_est, p_true, q_true, pts)
    if d.size == 0:
        nan = float("nan")
        return {"rss": nan, "peak": nan, "rms": nan, "sum_mean": nan, "sum_peak": nan, "points": int(len(pts))}
    s = d.sum(axis=1)
    return {
        "rss": float(np.sqrt(np.sum(d * d)) * 1e3),
        "peak": float(d.max() * 1e3),
        "rms": float(np.sqrt(np.mean(d * d)) * 1e3),
        "sum_mean": float(s.mean() * 1e3),
        "sum_peak": float(s.max() * 1e3),
        "points": int(len(pts)),
    }


# --- noise -----------------------------------------------------------------------------------------


def highpass_residual(
    t_s: np.ndarray, x: np.ndarray, cutoff_hz: float = HIGHPASS_CUTOFF_HZ, order: int = FILTER_ORDER
) -> tuple[np.ndarray, float]:
    """The part of irregularly timed samples ``x`` (N,) or (N, D) above ``cutoff_hz``, at the
    sample times: ``x_k - L(t_k)``, where ``L`` is the zero-phase Butterworth low-pass
    (:func:`hiball.motion.filtfilt`, order ``order`` each way) of ``x`` resampled by linear
    interpolation on a uniform grid at the samples' mean rate, read back at ``t_k`` by linear
    interpolation. Returns ``(residual, rate_hz)``.

    Why not high-pass the resampled series itself: linear interpolation of white noise between
    samples at irregular times averages neighbours, and lowers its standard deviation by up to
    ``sqrt(2/3)`` (an 18 % bias) — the noise is exactly what we measure. The low-passed part, by
    contrast, has no energy near the grid rate (kHz against 2 Hz), so interpolating it there and
    back loses nothing, and the residual keeps every sample's noise whole.
    """
    t = np.asarray(t_s, dtype=float)
    xs = np.asarray(x, dtype=float)
    if xs.ndim == 1:
        xs = xs[:, None]
    n = len(t)
    if n < 16 or not np.all(np.diff(t) > 0):
        raise ValueError(f"high-pass needs at least 16 samples at strictly increasing times (got {n})")
    rate_hz = (n - 1) / (t[-1] - t[0])
    if not cutoff_hz < 0.5 * rate_hz:
        raise ValueError(f"cutoff {cutoff_hz} Hz must be below half the sample rate {rate_hz:.1f} Hz")
    grid = np.linspace(t[0], t[-1], n)
    out = np.empty_like(xs)
    for a in range(xs.shape[1]):
        low = np.asarray(filtfilt(np.interp(grid, t, xs[:, a]), cutoff_hz, rate_hz, order))
        out[:, a] = xs[:, a] - np.interp(t, grid, low)
    return (out[:, 0] if np.ndim(x) == 1 else out), float(rate_hz)


def _axis_std(x: np.ndarray) -> tuple[float, list[float]]:
    s = np.std(x, axis=0)
    return float(np.sqrt(np.mean(s * s))), [float(v) for v in s]


def noise_moving(
    t_s: np.ndarray,
    p_est: np.ndarray,
    q_est: np.ndarray,
    p_ref: np.ndarray | None = None,
    q_ref: np.ndarray | None = None,
    cutoff_hz: float = HIGHPASS_CUTOFF_HZ,
    edge_s: float = 1.0,
) -> dict[str, Any]:
    """Estimate noise while moving (§6.1.2): content above ``cutoff_hz``, per axis, RMS over
    axes of the per-axis standard deviations (mm, deg), leaving out ``edge_s`` at each end.

    Orientation is not a vector space, so it is high-passed as the small rotation vector
    ``log(q_ref^-1 q_est)`` (ball frame). With the truth as reference (``p_ref``/``q_ref``
    given; simulation) the series is the tracking error — small everywhere, so the rotation
    vector is linear in it, and high-passing it equals high-passing the estimates except that
    true motion above 2 Hz (none in recorded paths, which are low-passed at 2 Hz) is not
    mistaken for noise. The same is done for position. Without a reference (real data) the
    paper's way is followed: position ``p - L(p)`` and orientation relative to the low-passed
    estimate (quaternion components made sign-continuous, low-passed, renormalised).

    Motion near the cutoff leaks through: the zero-phase filter's low-pass magnitude is
    ``1 / (1 + (f / f_c)^8)``, so a 1 Hz motion leaves 0.4 % of its amplitude above the cut and
    a 1.5 Hz one 9 % — the vertical bob of walking (near 2 Hz) alone gives millimetres. That is
    why the truth is the reference whenever it is known.
    """
    t = np.asarray(t_s, float)
    p = np.asarray(p_est, float)
    q = np.asarray(q_est, float)
    if p_ref is not None and q_ref is not None:
        pos_hp, rate = highpass_residual(t, p - np.asarray(p_ref, float), cutoff_hz)
        rv = quat_to_rotvec(quat_mul(quat_conj(q_ref), q))
        rot_hp, _ = highpass_residual(t, rv, cutoff_hz)
        reference = "truth"
    else:
        pos_hp, rate = highpass_residual(t, p, cutoff_hz)
        qc = q.copy()
        flip = np.cumprod(np.where(np.sum(qc[1:] * qc[:-1], axis=1) < 0, -1.0, 1.0))
        qc[1:] *= flip[:, None]
        smooth = qc - highpass_residual(t, qc, cutoff_hz)[0]
        smooth /= np.linalg.norm(smooth, axis=1, keepdims=True)
        rot_hp = quat_to_rotvec(quat_mul(quat_conj(smooth), q))
        reference = "low-passed estimate"
    keep = (t >= t[0] + edge_s) & (t <= t[-1] - edge_s)
    if keep.sum() < 2:
        raise ValueError(f"no estimates left after leaving out {edge_s} s at each end of {t[-1] - t[0]:.3f} s")
    ps, pax = _axis_std(pos_hp[keep])
    rs, rax = _axis_std(rot_hp[keep])
    return {
        "position_std_mm": ps * 1e3,
        "position_std_mm_per_axis": [v * 1e3 for v in pax],
        "orientation_std_deg": math.degrees(rs),
        "orientation_std_deg_per_axis": [math.degrees(v) for v in rax],
        "method": f"high-pass {cutoff_hz:g} Hz (reference: {reference})",
        "rate_hz": rate,
        "samples": int(keep.sum()),
    }


def noise_stationary(p_est: np.ndarray, q_est: np.ndarray, q_ref: np.ndarray | None = None) -> dict[str, Any]:
    """Estimate noise of a still ball (§6.1.2): the plain standard deviation of the estimates
    per axis, RMS over axes (mm, deg). Orientation as rotation vectors relative to ``q_ref``
    (the truth; default the first estimate) — the standard deviation removes any constant
    offset, so the reference only keeps the vectors small."""
    p = np.asarray(p_est, float)
    q = np.asarray(q_est, float)
    if len(p) < 2:
        raise ValueError("the standard deviation needs at least 2 estimates")
    ref = np.broadcast_to(q[0], q.shape) if q_ref is None else np.asarray(q_ref, float)
    rv = quat_to_rotvec(quat_mul(quat_conj(ref), q))
    ps, pax = _axis_std(p)
    rs, rax = _axis_std(rv)
    return {
        "position_std_mm": ps * 1e3,
        "position_std_mm_per_axis": [v * 1e3 for v in pax],
        "orientation_std_deg": math.degrees(rs),
        "orientation_std_deg_per_axis": [math.degrees(v) for v in rax],
        "method": "standard deviation (stationary)",
        "samples": int(len(p)),
    }


# --- LED calibration -------------------------------------------------------------------------------


def rigid_fit(a_m: np.ndarray, b_m: np.ndarray) -> dict[str, Any]:
    """The rigid motion ``x -> R x + t`` that best maps points ``a`` onto ``b`` in least squares
    (Kabsch / Horn, SVD of the cross-covariance, reflection excluded), and the RMS residual
    ``sqrt(mean |R a + t - b|^2)``. For LED maps: autocalibration refines every LED relative to
    the others, but the map as a whole can drift with the pose (the world frame is held only by
    the design positions' prior), so the residual after the fit measures the map's shape and
    ``rotation_deg`` (about the centroid) / ``translation_m`` (of the centroid) its drift. NaN for fewer than 3 points."""
    a = np.asarray(a_m, float)
    b = np.asarray(b_m, float)
    nan = float("nan")
    if len(a) < 3:
        return {"rms_m": nan, "rotation_deg": nan, "translation_m": nan, "R": None, "t": None}
    ca, cb = a.mean(axis=0), b.mean(axis=0)
    u, _, vt = np.linalg.svd((a - ca).T @ (b - cb))
    d = np.sign(np.linalg.det(vt.T @ u.T)) or 1.0
    r = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    t = cb - r @ ca
    res = np.linalg.norm(a @ r.T + t - b, axis=1)
    angle = math.degrees(math.acos(max(-1.0, min(1.0, (np.trace(r) - 1.0) / 2.0))))
    return {"rms_m": float(np.sqrt(np.mean(res * res))), "rotation_deg": angle, "translation_m": float(np.linalg.norm(cb - ca)), "R": r, "t": t}



def led_error_fields(cal: Mapping[str, Any]) -> dict[str, float]:
    """The LED map's error figures of :func:`led_calibration`'s result under the names every
    command's JSON gives them (``led_error_rms_mm_initial``, ``..._final``, each also over all
    measured LEDs and after a rigid fit)."""
    return {
        f"led_error_rms_mm_{when}{over}": cal[f"{when}_rms_mm{over}"]
        for over in ("", "_all_measured", "_rigid")
        for when in ("initial", "final")
    }


def led_calibration(
    design_m: np.ndarray, true_m: np.ndarray, final_m: np.ndarray, measured: np.ndarray, min_updates: int = MIN_LED_UPDATES
) -> dict[str, Any]:
    """RMS over LEDs of the 3-D error length ``|l - l_true|``, mm, for the design positions
    (``initial``) and the run's LED estimates (``final``), over LEDs with ``measured >=
    min_updates`` and over all with ``measured >= 1``; NaN when a set is empty."""
    design = np.asarray(design_m, float)
    true = np.asarray(true_m, float)
    final = np.asarray(final_m, float)
    counts = np.asarray(measured)
    if not (design.shape == true.shape == final.shape and design.ndim == 2 and design.shape[1] == 3 and counts.shape == (len(design),)):
        raise ValueError(f"LED arrays disagree: design {design.shape}, true {true.shape}, final {final.shape}, counts {counts.shape}")

    def rms(a: np.ndarray, sel: np.ndarray) -> float:
        if not sel.any():
            return float("nan")
        e = np.linalg.norm(a[sel] - true[sel], axis=1)
        return float(np.sqrt(np.mean(e * e)) * 1e3)

    often = counts >= min_updates
    any_ = counts >= 1
    fit_final = rigid_fit(final[often], true[often])
    fit_initial = rigid_fit(design[often], true[often])
    return {
        "initial_rms_mm": rms(design, often),
        "final_rms_mm": rms(final, often),
        "initial_rms_mm_all_measured": rms(design, any_),
        "final_rms_mm_all_measured": rms(final, any_),
        "initial_rms_mm_rigid": fit_initial["rms_m"] * 1e3,
        "final_rms_mm_rigid": fit_final["rms_m"] * 1e3,
        "final_rigid_rotation_deg": fit_final["rotation_deg"],
        "final_rigid_translation_mm": fit_final["translation_m"] * 1e3,
        "leds_measured": int(any_.sum()),
        "leds_measured_min": int(often.sum()),
        "min_updates": int(min_updates),
        "leds": int(len(design)),
        "initial_error_mm": np.linalg.norm(design - true, axis=1) * 1e3,
        "final_error_mm": np.linalg.norm(final - true, axis=1) * 1e3,
        "final_error_rigid_mm": (
            np.linalg.norm(final @ fit_final["R"].T + fit_final["t"] - true, axis=1) * 1e3
            if fit_final["R"] is not None
            else np.full(len(final), np.nan)
        ),
    }


# --- a whole run -------------------------------------------------------------------------------------


def windows(span_s: float, settle_s: float = 1.0, edge_s: float = 1.0) -> tuple[float, float]:
    """The convergence and filter-edge times actually left out of a run ``span_s`` long: as
    asked, but for runs under 4 s each shrunk to a quarter of what is left."""
    settle = min(settle_s, 0.25 * span_s)
    edge = min(edge_s, 0.25 * (span_s - settle))
    return settle, edge


def summarize(
    run: SimulationRun | dict[str, Any],
    lab: Any,
    path_is_stationary: bool,
    *,
    ball: int = 0,
    duration_s: float | None = None,
    point_distance_m: float = DEFAULT_POINT_DISTANCE_M,
    settle_s: float = 1.0,
    edge_s: float = 1.0,
    cutoff_hz: float = HIGHPASS_CUTOFF_HZ,
    min_led_updates: int = MIN_LED_UPDATES,
) -> RunSummary:
    """Every figure of a run from :func:`hiball.lab.simulate` on ``lab`` (see the module doc
    for the definitions) as a flat, JSON-ready dict; arrays for plots are under ``"series"``
    (pop it before printing). ``duration_s`` is the simulated time (default: the log's span).

    ``estimates_per_second`` counts the estimates that fused a measurement (``updated``) per
    simulated second; ``cycles_per_second`` counts every estimate (one per measurement cycle,
    whatever its outcome). ``compute_us_per_update`` is the wall time of the whole closed loop
    (simulator included) per update: compute time only, not the hardware's measurement time.
    ``compute_us_per_estimate`` is the same per estimate, split into the simulator's share
    (``simulator_compute_us_per_estimate``: the lab simulating measurements) and the tracker's
    (``tracker_compute_us_per_estimate``: the rest — selection, the filter, acquisition, the
    lock monitor and the log). A run without ``simulator_seconds`` gives NaN for both.
    """
    t_all = np.asarray(run["t_s"], float)
    sel = np.asarray(run["ball"]) == ball
    if not sel.any():
        raise ValueError(f"the run has no estimates for ball {ball}")
    t = t_all[sel]
    if not np.all(np.diff(t) > 0):
        raise ValueError(f"estimate times of ball {ball} are not strictly increasing")
    p, q = np.asarray(run["position_m"])[sel], np.asarray(run["quat_xyzw"])[sel]
    pt, qt = np.asarray(run["true_position_m"])[sel], np.asarray(run["true_quat_xyzw"])[sel]
    kind = np.asarray(run["kind"])
    stats = run["stats"]
    span = float(t[-1] - t[0])
    sim_s = float(duration_s) if duration_s is not None else span
    settle, edge = windows(span, settle_s, edge_s)
    after = t >= t[0] + settle

    pos_err = position_error_m(p, pt)
    ori_err = orientation_error_rad(q, qt)
    em = error_metric(p[after], q[after], pt[after], qt[after], point_distance_m)
    nan3 = [float("nan")] * 3
    too_short = {"position_std_mm": float("nan"), "orientation_std_deg": float("nan"), "position_std_mm_per_axis": nan3, "orientation_std_deg_per_axis": nan3}
    if path_is_stationary:
        if after.sum() >= 2:
            noise = noise_stationary(p[after], q[after], qt[after])
        else:
            noise = dict(too_short, method="run too short for a standard deviation")
    elif span - settle - 2 * edge >= 2.0 / cutoff_hz:  # at least a few cycles of the cutoff
        noise = noise_moving(t[after], p[after], q[after], pt[after], qt[after], cutoff_hz, edge)
        truth_free = noise_moving(t[after], p[after], q[after], None, None, cutoff_hz, edge)
    else:
        noise = dict(too_short, method=f"run too short for the {cutoff_hz:g} Hz high-pass (needs {2.0 / cutoff_hz:g} s after convergence and filter edges)")
        truth_free = too_short

    updated = kind == 0
    led = np.asarray(run["led"])
    n_leds = len(np.asarray(run["led_positions_m"]))
    measured = np.bincount(led[updated].astype(np.int64), minlength=n_leds)[:n_leds]
    cal = led_calibration(lab.ceiling.positions(), lab.true_led_positions(), run["led_positions_m"], measured, min_led_updates)

    updates = int(stats["updates"])
    wall = float(run["wall_seconds"])
    sim_wall = float(cast("dict[str, Any]", run).get("simulator_seconds", math.nan))
    out: dict[str, Any] = {
        "duration_s": sim_s,
        "estimates": int(len(t_all)),
        "estimates_per_second": float(updated.sum() / sim_s) if sim_s > 0 else float("nan"),
        "cycles_per_second": float(len(t_all) / sim_s) if sim_s > 0 else float("nan"),
        "measurements": int(stats["measurements"]),
        "updates": updates,
        "rejected": int(stats["rejected"]),
        "rejected_by_reason": dict(stats["rejected_by_reason"]),
        "not_seen": int(stats["not_seen"]),
        "saturated": int(stats["saturated"]),
        "no_candidate": int(stats["no_candidate"]),
        "lost_lock": int(stats["lost_lock"]),
        "lost_lock_by_reason": dict(stats.get("lost_lock_by_reason", {})),
        "locked_fraction": float(np.mean(np.asarray(run["locked"])[sel])),
        "settle_s": settle,
        "noise_edge_s": 0.0 if path_is_stationary else edge,
        "position_rmse_mm": float(np.sqrt(np.mean(pos_err[after] ** 2)) * 1e3),
        "position_peak_mm": float(pos_err[after].max() * 1e3),
        "orientation_rmse_deg": math.degrees(float(np.sqrt(np.mean(ori_err[after] ** 2)))),
        "orientation_peak_deg": math.degrees(float(ori_err[after].max())),
        "error_metric_rss": em["rss"],
        "error_metric_peak": em["peak"],
        "error_metric_rms": em["rms"],
        "error_metric_sum_mean": em["sum_mean"],
        "error_metric_sum_peak": em["sum_peak"],
        "error_metric_units": "mm",
        "error_metric_points": em["points"],
        "error_metric_point_distance_m": float(point_distance_m),
        "noise_position_std_mm": noise["position_std_mm"],
        "noise_orientation_std_deg": noise["orientation_std_deg"],
        "noise_position_std_mm_per_axis": noise["position_std_mm_per_axis"],
        "noise_orientation_std_deg_per_axis": noise["orientation_std_deg_per_axis"],
        "noise_method": noise["method"],
        **led_error_fields(cal),
        "led_map_rotation_deg": cal["final_rigid_rotation_deg"],
        "led_map_translation_mm": cal["final_rigid_translation_mm"],
        "leds_measured": cal["leds_measured"],
        f"leds_measured_{min_led_updates}": cal["leds_measured_min"],
        "wall_seconds": wall,
        "compute_us_per_update": wall / updates * 1e6 if updates else float("nan"),
        "compute_us_per_estimate": wall / len(t_all) * 1e6,
        "tracker_compute_us_per_estimate": (wall - sim_wall) / len(t_all) * 1e6,
        "simulator_compute_us_per_estimate": sim_wall / len(t_all) * 1e6,
    }
    if not path_is_stationary:
        out["noise_position_std_mm_truth_free"] = truth_free["position_std_mm"]
        out["noise_orientation_std_deg_truth_free"] = truth_free["orientation_std_deg"]
    out["series"] = {
        "t_s": t,
        "position_error_mm": pos_err * 1e3,
        "position_error_xyz_mm": (p - pt) * 1e3,
        "orientation_error_deg": np.degrees(ori_err),
        "position_m": p,
        "true_position_m": pt,
        "led_initial_error_mm": cal["initial_error_mm"],
        "led_final_error_mm": cal["final_error_mm"],
        "led_final_error_rigid_mm": cal["final_error_rigid_mm"],
        "led_measured": measured,
        "settle_s": settle,
        "stationary": bool(path_is_stationary),
    }
    return cast(RunSummary, out)
