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
25×25 table (least squares through the runtime's bilinear lookup, or §5.1's scan conversion).
The bench and the fit run in Rust (``hiball::sim::bench``, ``hiball::ball::calibrate``; every
default lives in the Rust ``BenchConfig``); this module is their Python face. The result is a
:class:`hiball.ball.CameraModel` (JSON format ``hiball-camera-model`` v1) that
``hiball simulate --camera-file`` loads, and the same calibration, cached, is the simulated lab's
default camera (``--camera bench``).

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

from ._hiball import (
    CameraModel,
    HiBall,
    TrueOptics,
    bench_calibrate as _bench_calibrate,
    bench_config_default_json,
    bench_measure_view as _bench_measure_view,
    camera_fit_table as _fit_table,
    camera_fit_view_matrix as _fit_view_matrix,
    camera_model_from_parts as _model_from_parts,
)

__all__ = [
    "ARCSEC_RAD",
    "BenchConfig",
    "CalibrationResult",
    "TABLE_NODES",
    "calibrate",
    "direction_from_angles",
    "angles_from_direction",
    "fit_dlt",
    "fit_table",
    "fit_with_centre",
    "lab_bench_config",
    "project",
    "measure_view",
    "model_from_parts",
    "ray_errors_arcsec",
    "scan_convert",
]

#: One arc-second, radians.
ARCSEC_RAD = math.pi / (180.0 * 3600.0)
#: Nodes per side of the deviation table (§5.1).
TABLE_NODES = 25


def lab_bench_config(lab_seed: int, ball: int = 0) -> "BenchConfig":
    """The bench configuration the simulated lab's default camera (``--camera bench``) uses for
    ball ``ball`` of a lab seeded ``lab_seed``: the defaults with the bench's noise seeded from
    both, so ``hiball calibrate --seed N`` writes the very model ``hiball simulate --seed N``
    tracks with by default."""
    return BenchConfig(seed=int(json.loads(bench_config_default_json(int(lab_seed), int(ball)))["seed"]))


class BenchConfig:
    """How the simulated bench samples and measures: the Rust ``hiball::sim::bench::BenchConfig``
    (its fields and defaults, §5.1 where it says, are documented there) with the given
    overrides. Only the overrides are kept and sent; reading a field not overridden gives the
    Rust default. ``table_fit`` ("least-squares" or "scan-convert") and ``table_smoothing`` set
    the fit's table."""

    def __init__(self, **overrides: Any) -> None:
        defaults = json.loads(bench_config_default_json())
        if "seed" in overrides and not (isinstance(overrides["seed"], int) and 0 <= overrides["seed"] < 2**64):
            raise ValueError(f"seed must be an integer in [0, 2^64), got {overrides['seed']!r}")
        fit = dict(defaults["fit"])
        table = dict(fit["table"])
        kind = overrides.pop("table_fit", None)
        smoothing = overrides.pop("table_smoothing", None)
        if kind is not None or smoothing is not None:
            kind = kind or table["kind"]
            if kind == "least-squares":
                table = {"kind": kind, "smoothing": float(smoothing if smoothing is not None else table.get("smoothing", 0.3))}
            elif kind == "scan-convert":
                if smoothing is not None:
                    raise ValueError("table_smoothing applies to table_fit 'least-squares' only")
                table = {"kind": kind}
            else:
                raise ValueError(f"table_fit must be 'least-squares' or 'scan-convert', got {kind!r}")
            overrides["fit"] = dict(fit, table=table)
        for key in overrides:
            if key not in defaults:
                raise ValueError(f"unknown bench config key {key!r}; known keys: {', '.join(sorted(defaults))}")
        if "led_distances_m" in overrides:
            overrides["led_distances_m"] = [float(d) for d in overrides["led_distances_m"]]
            if len(overrides["led_distances_m"]) >= 2 and "fit" not in overrides:
                overrides["fit"] = dict(fit, hold_design_centre=False)
        self._overrides = overrides
        self._values = dict(defaults, **overrides)

    def __getattr__(self, name: str) -> Any:
        values = self.__dict__.get("_values", {})
        if name in values:
            return values[name]
        raise AttributeError(name)

    def to_json(self) -> str:
        """The overrides only, as the Rust side reads them (defaults filled in there)."""
        return json.dumps(self._overrides)

    def __repr__(self) -> str:
        return f"BenchConfig({', '.join(f'{k}={v!r}' for k, v in self._overrides.items())})"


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


def measure_view(
    optics: TrueOptics,
    view: int,
    cfg: BenchConfig | None = None,
    seed: int = 0,
    distance_m: float | None = None,
    params: Any = None,
    ball: HiBall | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The bench's measurements of one view with the LED ``distance_m`` away (default: the
    first of ``cfg.led_distances_m``), in Rust: ``(points (N, 3), mean uv (N, 2), std uv (N, 2))``.

    ``points`` are where the calibrator *believes* the LED is in the ball frame (from the
    commanded angles); the images are of where it truly is (the angles actually reached)."""
    cfg = cfg or BenchConfig()
    dist = float(distance_m if distance_m is not None else cfg.led_distances_m[0])
    return _bench_measure_view(optics, int(view), dist, cfg.to_json(), int(seed), params, ball)


def fit_dlt(points: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """3×4 view matrix ``V`` with ``[cx, cy, cz] = V [p, 1]``, ``uv = (cx, cy)/cz``, by normalised
    linear least squares (module doc, in Rust), scaled so row 3's first three entries have unit
    norm and ``cz > 0`` for the samples. Raises ``ValueError`` if fewer than 6 samples or
    degenerate."""
    return _fit_view_matrix(points, uv)


def fit_with_centre(points: np.ndarray, uv: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """3×4 view matrix ``V = M [I | −c]`` with its centre of projection held at ``centre`` and
    the 3×3 ``M`` fitted by normalised linear least squares (in Rust; the doc of
    ``hiball::ball::calibrate::fit_view_matrix_with_centre`` says how and why: with the bench's
    LED at one distance the full DLT's centre of projection is unobservable)."""
    c = [float(x) for x in np.asarray(centre, float).reshape(3)]
    return _fit_view_matrix(points, uv, c)


def project(v: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Ideal sensor coordinates (N, 2) of points (N, 3) through the 3×4 matrix ``v``."""
    c = np.c_[points, np.ones(len(points))] @ np.asarray(v, float).T
    result: np.ndarray = c[:, :2] / c[:, 2:3]
    return result


def scan_convert(uv_measured: np.ndarray, deviation: np.ndarray, active_side_m: float) -> np.ndarray:
    """The 25×25×2 table (node ``(i, j)`` at ``(−a/2 + i·a/24, −a/2 + j·a/24)``) by §5.1's scan
    conversion of deviations at measured positions (in Rust: each sample binned to its nearest
    node, a node's value the bin's mean corrected to the node by the bin's slope, empty nodes
    filled from their neighbours). Raises ``ValueError`` when no sample lands on the area."""
    return _fit_table(uv_measured, deviation, float(active_side_m), "scan-convert")


def fit_table(uv_measured: np.ndarray, deviation: np.ndarray, active_side_m: float, smoothing: float | None = None) -> np.ndarray:
    """The 25×25×2 table whose bilinear interpolation — the very lookup the tracker does — best
    reproduces the samples' deviations in least squares, plus ``smoothing`` (default: the Rust
    bench fit's) times the discrete Laplacian of every node (in Rust)."""
    return _fit_table(uv_measured, deviation, float(active_side_m), "least-squares", None if smoothing is None else float(smoothing))


def model_from_parts(matrices: Iterable[np.ndarray], tables: Iterable[np.ndarray], active_side_m: float) -> CameraModel:
    """A :class:`CameraModel` from 26 view matrices (3, 4) and tables (25, 25, 2), each view
    validated (in Rust)."""
    matrices = [np.asarray(m, float).tolist() for m in matrices]
    tables = [np.asarray(t, float).tolist() for t in tables]
    if len(matrices) != 26 or len(tables) != 26:
        raise ValueError(f"expected 26 views, got {len(matrices)} matrices and {len(tables)} tables")
    return _model_from_parts(matrices, tables, float(active_side_m))


def calibrate(
    optics: TrueOptics,
    cfg: BenchConfig | None = None,
    ball: HiBall | None = None,
    progress: Callable[[Iterable[int]], Iterable[int]] | None = None,
    params: Any = None,
) -> CalibrationResult:
    """Calibrate one unit on the simulated bench (module doc), in one Rust call. ``params`` are
    the unit's sensor parameters (default: the Rust defaults). ``progress`` is accepted for
    compatibility and wraps nothing (the whole bench is one call)."""
    cfg = cfg or BenchConfig()
    started = time.perf_counter()
    out = _bench_calibrate(optics, cfg.to_json(), params, ball)
    return CalibrationResult(out["model"], list(out["rays_per_view"]), list(out["sensor_std_arcsec"]), time.perf_counter() - started, cfg)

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
