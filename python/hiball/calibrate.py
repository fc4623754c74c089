"""Bench-top (offline) HiBall calibration (paper §5.1), simulated.

The bench: a goniometer of two motors whose axes intersect at the ball's origin — the outer about
the vertical, the inner about a horizontal axis carried by the outer — and one LED fixed
``led_distances_m`` away (one, 3 m, by default), centred in the top lens's view when both motors are at zero (that ray
defines ball +z). Commanding the motors to ``(a, b)`` (outer, inner) turns the ball so that the LED
lies along the ball-frame direction

    d(a, b) = (-sin a, cos a sin b, cos a cos b)          (so a = -asin d_x, b = atan2(d_y, d_z)),

the inverse of ``R = R_vertical(a) R_horizontal(b)`` applied to the LED direction. The motors
reach each commanded angle with normal error of ``goniometer_sigma_arcsec`` (6 arc-seconds, §5.1:
"we further calibrated them to six arc seconds"), drawn once per positioning.

For each of the 26 views the bench samples LED directions on a square grid in the tangent plane
of the view's axis, ``spacing_arcmin`` (6′, §5.1) apart, and keeps those the view sees; each is
measured ``repeats`` times (100, §5.1) through the full sensor noise model
(:func:`hiball.sensor.simulate_readings` / :func:`hiball.sensor.interpret`, dark-light-dark) and
averaged. The spot and its photocurrent come from the unit's true optics
(:meth:`hiball.ball.TrueOptics.image`): an SFH 487 P LED on its axis (0.06 W/sr per ampere, the
ceiling's emitter model) driven at ``led_current_a`` through the view's collecting area at the
LED's distance, times the LEPD's responsivity.

Fit (§5.1): per view, the 3×4 matrix by normalised linear least squares (DLT: Hartley
normalisation, then a second pass whose rows are divided by the first pass's depth so the
residual is the image error), then the deviations ``measured − V-projection`` resampled into the
25×25 table by scan conversion (each sample binned to the node nearest its measured position) and
averaging (the bin's mean corrected to the node by the bin's least-squares slope; empty nodes
filled from their neighbours) — the same resampling as the Rust core's
``CameraModel::from_true_optics``, which fits noise-free rays from the truth directly; this module
replaces that shortcut by measurements. The result is a :class:`hiball.ball.CameraModel` (JSON
format ``hiball-camera-model`` v1) that ``hiball simulate --camera-file`` loads.

Example::

    from hiball import calibrate
    from hiball.ball import TrueOptics
    result = calibrate.calibrate(TrueOptics.unit(seed=1), calibrate.BenchConfig(repeats=10))
    result.model.write_json("camera.json")
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from typing import Any, Callable, Iterable

import numpy as np

from . import sensor
from ._hiball import CameraModel, HiBall, TrueOptics

__all__ = [
    "ARCSEC_RAD",
    "BenchConfig",
    "CalibrationResult",
    "TABLE_NODES",
    "calibrate",
    "direction_from_angles",
    "angles_from_direction",
    "fit_dlt",
    "fit_with_centre",
    "project",
    "measure_view",
    "model_from_parts",
    "ray_errors_arcsec",
    "scan_convert",
    "view_directions",
]

#: One arc-second, radians.
ARCSEC_RAD = math.pi / (180.0 * 3600.0)
#: Nodes per side of the deviation table (§5.1).
TABLE_NODES = 25
#: On-axis radiant intensity per ampere of the bench LED, W/sr/A: the SFH 487 P, the ceiling's
#: emitter model (crates/hiball-core/src/ceiling/emitter.rs, datasheet).
LED_INTENSITY_W_PER_SR_PER_A = 0.06


@dataclasses.dataclass(frozen=True)
class BenchConfig:
    """How the simulated bench samples and measures (defaults from §5.1 where it says)."""

    #: LED distances from the ball's origin, m (chosen: one LED "a few metres" away, as §5.1 has
    #: it and as far as the ceiling's LEDs are). With one distance the centre of projection is
    #: unobservable and held at the design lens centre (:func:`fit_with_centre`); with two or more
    #: (the LED moved along its ray, not in the paper) the full DLT is fitted (:func:`fit_dlt`).
    led_distances_m: tuple[float, ...] = (3.0,)
    #: Goniometer precision per axis, arc-seconds (§5.1: six).
    goniometer_sigma_arcsec: float = 6.0
    #: Angular spacing of the sampled rays, arc-minutes (§5.1: about six).
    spacing_arcmin: float = 6.0
    #: Measurements averaged per ray (§5.1: 100).
    repeats: int = 100
    #: Half-width of the sampled square as a multiple of the view's half field of view (chosen:
    #: > 1 so the whole LEPD is covered despite the secondary views' distortion shift; rays
    #: the view does not see are dropped).
    grid_half_width_fov: float = 1.3
    #: LED drive, A, and integrations per phase (chosen: the ceiling's full drive with the
    #: AGC's longest integration at this range stays well below saturation).
    led_current_a: float = 2.0
    integrations: int = 8
    #: How the deviations become the table: "scan-convert" (§5.1: bin to the nearest node and
    #: average, :func:`scan_convert`) or "least-squares" (:func:`fit_table`).
    table_fit: str = "least-squares"
    #: Weight of the Laplacian in :func:`fit_table`.
    table_smoothing: float = 0.3
    #: Seed of the bench's one RNG stream (goniometer and sensor noise).
    seed: int = 1


@dataclasses.dataclass
class CalibrationResult:
    """What :func:`calibrate` returns: the model and per-view figures."""

    model: CameraModel
    samples_per_view: list[int]
    sensor_std_arcsec: list[float]
    wall_seconds: float
    config: BenchConfig


def direction_from_angles(a_rad: np.ndarray, b_rad: np.ndarray) -> np.ndarray:
    """Ball-frame unit direction of the LED with the goniometer at outer ``a``, inner ``b``
    (module doc), shape (N, 3)."""
    a, b = np.asarray(a_rad, float), np.asarray(b_rad, float)
    return np.stack([-np.sin(a), np.cos(a) * np.sin(b), np.cos(a) * np.cos(b)], axis=-1)


def angles_from_direction(d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Goniometer angles ``(a, b)`` that put the LED along unit directions ``d`` (N, 3)."""
    d = np.asarray(d, float)
    return -np.arcsin(np.clip(d[:, 0], -1.0, 1.0)), np.arctan2(d[:, 1], d[:, 2])


def _perpendicular_pair(axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    helper = np.array([1.0, 0.0, 0.0]) if abs(axis[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(axis, helper)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(axis, e1)


def view_directions(ball: HiBall, view: int, spacing_rad: float, half_width_fov: float) -> np.ndarray:
    """Unit directions on a square grid in the tangent plane of ``view``'s axis, ``spacing_rad``
    apart near the axis, out to ``half_width_fov`` half fields of view, shape (N, 3)."""
    axis = np.asarray(ball.view_axes()[view], float)
    e1, e2 = _perpendicular_pair(axis)
    half = half_width_fov * math.tan(0.5 * math.radians(float(ball.fov_deg()[view])))
    step = math.tan(spacing_rad)
    n = int(math.ceil(half / step))
    x = np.arange(-n, n + 1) * step
    gx, gy = np.meshgrid(x, x, indexing="ij")
    d = axis[None, :] + gx.reshape(-1, 1) * e1 + gy.reshape(-1, 1) * e2
    result: np.ndarray = d / np.linalg.norm(d, axis=1, keepdims=True)
    return result


def measure_view(
    optics: TrueOptics,
    ball: HiBall,
    view: int,
    cfg: BenchConfig,
    rng: np.random.Generator,
    params: Any = None,
    distance_m: float | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The bench's measurements of one view with the LED ``distance_m`` away (default: the
    first of ``cfg.led_distances_m``): ``(points (N, 3), mean uv (N, 2), std uv (N, 2))``.

    ``points`` are where the calibrator *believes* the LED is in the ball frame (from the
    commanded angles); the images are of where it truly is (the angles actually reached)."""
    params = params if params is not None else sensor.SensorParams()
    d_cmd = view_directions(ball, view, cfg.spacing_arcmin / 60.0 * math.pi / 180.0, cfg.grid_half_width_fov)
    a, b = angles_from_direction(d_cmd)
    sig = cfg.goniometer_sigma_arcsec * ARCSEC_RAD
    a_true = a + rng.normal(0.0, sig, a.shape)
    b_true = b + rng.normal(0.0, sig, b.shape)
    dist = float(distance_m if distance_m is not None else cfg.led_distances_m[0])
    p_true = dist * direction_from_angles(a_true, b_true)
    p_cmd = dist * direction_from_angles(a, b)
    uv, area, _cos = optics.image(view, p_true)
    seen = np.isfinite(uv[:, 0])
    uv, area, p_true, p_cmd = uv[seen], area[seen], p_true[seen], p_cmd[seen]
    lens = np.asarray(ball.lens_centres()[[v["lens"] for v in ball.views][view]], float)
    range2 = np.sum((p_true - lens) ** 2, axis=1)
    power_w = LED_INTENSITY_W_PER_SR_PER_A * cfg.led_current_a * area / range2
    current = float(params.get("responsivity_a_per_w")) * power_w
    r = int(cfg.repeats)
    raw = sensor.simulate_readings(
        params, np.repeat(uv, r, axis=0), np.repeat(current, r), led_current_a=cfg.led_current_a,
        integrations=cfg.integrations, seed=int(rng.integers(0, 2**63)),
    )
    _strength, uv_m, _var, outcome = sensor.interpret(raw, params)
    ok = (outcome == sensor.OUTCOME_SEEN).reshape(-1, r)
    uv_m = uv_m.reshape(-1, r, 2)
    good = ok.sum(axis=1) >= r // 2  # keep rays seen in at least half their repeats
    uv_m = np.where(ok[:, :, None], uv_m, np.nan)[good]
    mean = np.nanmean(uv_m, axis=1)
    std = np.nanstd(uv_m, axis=1)
    return p_cmd[good], mean, std


def fit_dlt(points: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """3×4 view matrix ``V`` with ``[cx, cy, cz] = V [p, 1]``, ``uv = (cx, cy)/cz``, by normalised
    linear least squares (module doc), scaled so row 3's first three entries have unit norm and
    ``cz > 0`` for the samples. Raises ``ValueError`` if fewer than 6 samples or degenerate."""
    p, uv = np.asarray(points, float), np.asarray(uv, float)
    if len(p) < 6:
        raise ValueError(f"DLT needs at least 6 samples, got {len(p)}")
    c3, c2 = p.mean(axis=0), uv.mean(axis=0)
    d3 = np.linalg.norm(p - c3, axis=1).mean()
    d2 = np.linalg.norm(uv - c2, axis=1).mean()
    if not (d3 > 0 and d2 > 0):
        raise ValueError("DLT samples are degenerate (all at one point)")
    k3, k2 = math.sqrt(3) / d3, math.sqrt(2) / d2
    t3 = np.array([[k3, 0, 0, -k3 * c3[0]], [0, k3, 0, -k3 * c3[1]], [0, 0, k3, -k3 * c3[2]], [0, 0, 0, 1]])
    t2 = np.array([[k2, 0, -k2 * c2[0]], [0, k2, -k2 * c2[1]], [0, 0, 1]])
    x = np.c_[p, np.ones(len(p))] @ t3.T
    un = (uv - c2) * k2

    def solve(w: np.ndarray) -> np.ndarray:
        n = len(x)
        a = np.zeros((2 * n, 12))
        a[0::2, 0:4] = w[:, None] * x
        a[0::2, 8:12] = -(w * un[:, 0])[:, None] * x
        a[1::2, 4:8] = w[:, None] * x
        a[1::2, 8:12] = -(w * un[:, 1])[:, None] * x
        _, s, vt = np.linalg.svd(a, full_matrices=False)
        if not s[-2] > 1e-12 * s[0]:
            raise ValueError("DLT is degenerate (rank-deficient design)")
        m = vt[-1].reshape(3, 4)
        result: np.ndarray = np.linalg.inv(t2) @ m @ t3
        return result

    v = solve(np.ones(len(x)))
    for _ in range(2):
        cz = np.c_[p, np.ones(len(p))] @ v[2]
        v = solve(1.0 / np.abs(cz))
    v = v / np.linalg.norm(v[2, :3])
    cz = np.c_[p, np.ones(len(p))] @ v[2]
    if np.median(cz) < 0:
        v = -v
    result: np.ndarray = v
    return result


def fit_with_centre(points: np.ndarray, uv: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """3×4 view matrix ``V = M [I | −c]`` with its centre of projection held at ``centre`` and
    the 3×3 ``M`` fitted by normalised linear least squares: each sample adds the rows
    ``[qᵀ 0 −u·qᵀ]``, ``[0 qᵀ −v·qᵀ]`` for its unit direction ``q`` from the centre, in a frame
    turned so the mean direction is +z and scaled to unit spread (image points centred and scaled
    to mean distance √2), solved by SVD; then once more with each sample's rows divided by its
    first-pass depth, so the residual is the image error. Same conventions as :func:`fit_dlt`.

    Why: with the bench's LED at one distance every sample lies on a sphere cap about the ball's
    origin a few degrees across — nearly a plane — and the full DLT's centre of projection is
    unobservable (the fit is degenerate and puts the centre on the cap). A centre error ``δ``
    across the view then only costs ``δ (1/r − 1/D)`` of ray angle at range ``r``."""
    p, uv, c = np.asarray(points, float), np.asarray(uv, float), np.asarray(centre, float)
    if len(p) < 5:
        raise ValueError(f"the fit needs at least 5 samples, got {len(p)}")
    q = p - c
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    z = q.mean(axis=0)
    z /= np.linalg.norm(z)
    x, y = _perpendicular_pair(z)
    rot = np.stack([x, y, z])
    qr = q @ rot.T
    sxy = max(float(np.sqrt(np.mean(qr[:, 0] ** 2 + qr[:, 1] ** 2))), 1e-12)
    t3 = np.diag([1.0 / sxy, 1.0 / sxy, 1.0]) @ rot
    qn = q @ t3.T
    c2 = uv.mean(axis=0)
    d2 = np.linalg.norm(uv - c2, axis=1).mean()
    if not d2 > 0:
        raise ValueError("the fit's samples are degenerate (all at one image point)")
    k2 = math.sqrt(2) / d2
    t2 = np.array([[k2, 0, -k2 * c2[0]], [0, k2, -k2 * c2[1]], [0, 0, 1]])
    un = (uv - c2) * k2

    def solve(w: np.ndarray) -> np.ndarray:
        a = np.zeros((2 * len(qn), 9))
        a[0::2, 0:3] = w[:, None] * qn
        a[0::2, 6:9] = -(w * un[:, 0])[:, None] * qn
        a[1::2, 3:6] = w[:, None] * qn
        a[1::2, 6:9] = -(w * un[:, 1])[:, None] * qn
        _, s, vt = np.linalg.svd(a, full_matrices=False)
        if not s[-2] > 1e-12 * s[0]:
            raise ValueError("the fit is degenerate (rank-deficient design)")
        result: np.ndarray = np.linalg.inv(t2) @ vt[-1].reshape(3, 3) @ t3
        return result

    m = solve(np.ones(len(qn)))
    m = solve(1.0 / np.abs(q @ m[2]))
    v = np.c_[m, -m @ c]
    v = v / np.linalg.norm(v[2, :3])
    if np.median(np.c_[p, np.ones(len(p))] @ v[2]) < 0:
        v = -v
    result: np.ndarray = v
    return result


def project(v: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Ideal sensor coordinates (N, 2) of points (N, 3) through the 3×4 matrix ``v``."""
    c = np.c_[points, np.ones(len(points))] @ v.T
    result: np.ndarray = c[:, :2] / c[:, 2:3]
    return result


def scan_convert(uv_measured: np.ndarray, deviation: np.ndarray, active_side_m: float) -> np.ndarray:
    """The 25×25×2 table (node ``(i, j)`` at ``(−a/2 + i·a/24, −a/2 + j·a/24)``) from samples'
    measured positions (N, 2) and deviations (N, 2): each sample binned to its nearest node; a
    node's value is its bin's least-squares plane evaluated at the node (the plain mean when the
    bin has fewer than 4 samples or is degenerate); empty nodes take the mean of their filled
    4-neighbours, repeatedly."""
    a = float(active_side_m)
    step = a / (TABLE_NODES - 1)
    idx = np.rint((uv_measured + 0.5 * a) / step).astype(int)
    inside = np.all((idx >= 0) & (idx < TABLE_NODES), axis=1)
    if not inside.any():
        raise ValueError("no sample lands on the active area")
    table = np.zeros((TABLE_NODES, TABLE_NODES, 2))
    filled = np.zeros((TABLE_NODES, TABLE_NODES), bool)
    order = np.lexsort((idx[inside, 1], idx[inside, 0]))
    ii, uu, dd = idx[inside][order], uv_measured[inside][order], deviation[inside][order]
    keys = ii[:, 0] * TABLE_NODES + ii[:, 1]
    starts = np.flatnonzero(np.r_[True, keys[1:] != keys[:-1]])
    ends = np.r_[starts[1:], len(keys)]
    for s, e in zip(starts, ends):
        i, j = ii[s]
        node = np.array([-0.5 * a + i * step, -0.5 * a + j * step])
        du = (uu[s:e] - node) / step
        val = dd[s:e].mean(axis=0)
        if e - s >= 4:
            g = np.c_[np.ones(e - s), du]
            if np.linalg.cond(g) < 1e3:
                val = np.linalg.lstsq(g, dd[s:e], rcond=None)[0][0]
        table[i, j] = val
        filled[i, j] = True
    while not filled.all():
        acc = np.zeros_like(table)
        cnt = np.zeros(filled.shape)
        for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            src = np.roll(filled, (di, dj), axis=(0, 1))
            val = np.roll(table, (di, dj), axis=(0, 1))
            # np.roll wraps around: drop the wrapped row/column.
            if di == 1:
                src[0, :] = False
            if di == -1:
                src[-1, :] = False
            if dj == 1:
                src[:, 0] = False
            if dj == -1:
                src[:, -1] = False
            acc += np.where(src[:, :, None], val, 0.0)
            cnt += src
        new = (~filled) & (cnt > 0)
        table[new] = acc[new] / cnt[new][:, None]
        filled |= new
    return table


def fit_table(uv_measured: np.ndarray, deviation: np.ndarray, active_side_m: float, smoothing: float = 0.3) -> np.ndarray:
    """The 25×25×2 table (node layout as :func:`scan_convert`) whose bilinear interpolation — the
    very lookup the tracker does — best reproduces the samples' deviations in least squares: one
    row per sample (its four bilinear weights), plus ``smoothing`` times the discrete Laplacian
    of every node (in node units; it decides nodes without samples and damps noise). Samples
    outside the active area are clamped to its edge, as the runtime lookup clamps."""
    a = float(active_side_m)
    n = TABLE_NODES
    step = a / (n - 1)
    s = np.clip((np.asarray(uv_measured, float) + 0.5 * a) / step, 0.0, n - 1)
    i = np.minimum(s[:, 0].astype(int), n - 2)
    j = np.minimum(s[:, 1].astype(int), n - 2)
    tu, tv = s[:, 0] - i, s[:, 1] - j
    m = len(s)
    rows = np.repeat(np.arange(m), 4)
    cols = np.stack([i * n + j, (i + 1) * n + j, i * n + j + 1, (i + 1) * n + j + 1], axis=1).ravel()
    vals = np.stack([(1 - tu) * (1 - tv), tu * (1 - tv), (1 - tu) * tv, tu * tv], axis=1).ravel()
    lap_r, lap_c, lap_v = [], [], []
    for k in range(n * n):
        ki, kj = divmod(k, n)
        nb = [(ki + di, kj + dj) for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1)) if 0 <= ki + di < n and 0 <= kj + dj < n]
        lap_r.append(k)
        lap_c.append(k)
        lap_v.append(float(len(nb)))
        for bi, bj in nb:
            lap_r.append(k)
            lap_c.append(bi * n + bj)
            lap_v.append(-1.0)
    from scipy import sparse
    from scipy.sparse.linalg import spsolve

    w = sparse.csr_matrix((vals, (rows, cols)), shape=(m, n * n))
    lap = sparse.csr_matrix((smoothing * np.asarray(lap_v), (lap_r, lap_c)), shape=(n * n, n * n))
    # Normal equations of the stacked problem [W; L] x = [d; 0] (sparse, 625 unknowns).
    normal = (w.T @ w + lap.T @ lap).tocsc()
    sol = np.stack([spsolve(normal, w.T @ np.asarray(deviation, float)[:, k]) for k in range(2)], axis=1)
    return sol.reshape(n, n, 2)


def model_from_parts(matrices: Iterable[np.ndarray], tables: Iterable[np.ndarray], active_side_m: float) -> CameraModel:
    """A :class:`CameraModel` from 26 view matrices (3, 4) and tables (25, 25, 2), through its
    JSON format (``hiball-camera-model`` v1), which validates every view."""
    matrices, tables = [np.asarray(m, float) for m in matrices], [np.asarray(t, float) for t in tables]
    if len(matrices) != 26 or len(tables) != 26:
        raise ValueError(f"expected 26 views, got {len(matrices)} matrices and {len(tables)} tables")
    for i, (m, t) in enumerate(zip(matrices, tables)):
        if m.shape != (3, 4) or t.shape != (TABLE_NODES, TABLE_NODES, 2):
            raise ValueError(f"view {i}: matrix must be (3, 4) and table (25, 25, 2), got {m.shape} and {t.shape}")
    views = []
    for i, (m, t) in enumerate(zip(matrices, tables)):
        views.append({
            "view": i,
            "view_matrix": np.asarray(m, float).tolist(),
            "active_side_m": float(active_side_m),
            "deviation_m": np.asarray(t, float).tolist(),
        })
    text = json.dumps({"format": "hiball-camera-model", "version": 1, "views": views}, indent=1)
    return CameraModel.from_json(text, "bench calibration")


def calibrate(
    optics: TrueOptics,
    cfg: BenchConfig | None = None,
    ball: HiBall | None = None,
    progress: Callable[[Iterable[int]], Iterable[int]] | None = None,
) -> CalibrationResult:
    """Calibrate one unit on the simulated bench (module doc). ``progress`` wraps the iteration
    over views (e.g. ``tqdm``)."""
    cfg = cfg or BenchConfig()
    ball = ball or HiBall.design()
    rng = np.random.default_rng(cfg.seed)
    params = sensor.SensorParams()
    side = float(ball.lepd_active_side_m)
    started = time.perf_counter()
    matrices, tables, counts, stds = [], [], [], []
    views: Iterable[int] = range(26)
    if progress is not None:
        views = progress(views)
    for view in views:
        got = [measure_view(optics, ball, view, cfg, rng, params, d) for d in cfg.led_distances_m]
        pts, uv, std = (np.concatenate(x) for x in zip(*got))
        if len(cfg.led_distances_m) >= 2:
            v = fit_dlt(pts, uv)
        else:
            v = fit_with_centre(pts, uv, np.asarray(ball.lens_centres()[ball.views[view]["lens"]], float))
        dev = uv - project(v, pts)
        tables.append(fit_table(uv, dev, side, cfg.table_smoothing) if cfg.table_fit == "least-squares" else scan_convert(uv, dev, side))
        matrices.append(v)
        counts.append(int(len(pts)))
        # Sensor noise of one measurement, as the angle it subtends at the lens (uv / focal).
        focal = float(ball.lens_to_lepd_m()[view])
        stds.append(float(np.sqrt(np.mean(std**2)) / focal / ARCSEC_RAD))
    model = model_from_parts(matrices, tables, side)
    return CalibrationResult(model, counts, stds, time.perf_counter() - started, cfg)


def ray_errors_arcsec(
    model: CameraModel,
    optics: TrueOptics,
    ball: HiBall | None = None,
    rays_per_view: int = 400,
    ranges_m: tuple[float, ...] = (1.5, 3.0),
    seed: int = 12345,
) -> dict[str, float]:
    """Ray error of ``model`` against the true optics on fresh rays: for random LEDs in each
    view's field at ``ranges_m``, the angle between the true LED and the model's ray of its
    (noise-free) measured image, arc-seconds. Returns ``rms``, ``max``, and per view class
    ``rms_primary``, ``rms_secondary``."""
    ball = ball or HiBall.design()
    rng = np.random.default_rng(seed)
    primary = [v["primary"] for v in ball.views]
    errs: list[np.ndarray] = []
    kinds: list[np.ndarray] = []
    for view in range(26):
        axis = np.asarray(ball.view_axes()[view], float)
        e1, e2 = _perpendicular_pair(axis)
        half = 1.3 * math.tan(0.5 * math.radians(float(ball.fov_deg()[view])))
        lens = np.asarray(ball.lens_centres()[ball.views[view]["lens"]], float)
        for r in ranges_m:
            xy = rng.uniform(-half, half, (rays_per_view * 2, 2))
            d = axis + xy[:, :1] * e1 + xy[:, 1:] * e2
            p = lens + r * d / np.linalg.norm(d, axis=1, keepdims=True)
            uv, _, _ = optics.image(view, p)
            seen = np.isfinite(uv[:, 0])
            p, uv = p[seen][:rays_per_view], uv[seen][:rays_per_view]
            origin, direction = model.ray_in_ball(view, model.ideal_from_measured(view, uv))
            to_p = p - origin
            cosang = np.sum(direction * to_p, axis=1) / np.linalg.norm(to_p, axis=1)
            sinang = np.linalg.norm(np.cross(direction, to_p), axis=1) / np.linalg.norm(to_p, axis=1)
            errs.append(np.arctan2(sinang, cosang) / ARCSEC_RAD)
            kinds.append(np.full(len(p), primary[view]))
    e, k = np.concatenate(errs), np.concatenate(kinds)

    def rms(x: np.ndarray) -> float:
        return float(np.sqrt(np.mean(x**2)))

    return {"rms": rms(e), "max": float(e.max()), "rms_primary": rms(e[k]), "rms_secondary": rms(e[~k]), "rays": int(len(e))}
