"""``hiball lab``: what the simulated lab is made of, and what the HiBall sees in it.

- Default: a readable summary of the built-in UNC lab (or ``--layout FILE.toml``): the ceiling
  (§4.2: LEDs, panels, ports and their daisy chains, extent, height, area under LEDs), the HiBall
  (§4.1: 26 views, fields of view, primary separation, lens and LEPD figures), the floor the
  built-in motion paths use, and the sensor's dark-light-dark cycle time at the drive AGC picks
  (§5.2).
- ``--json``: the same as one JSON object (numbers, not strings).
- ``--coverage``: over a grid of standing (1.7 m) and crouching (1.0 m) poses under the ceiling,
  top lens up, random yaw, by the lab's true optics and true (perturbed) LED positions: how many
  views see at least one LED, and how many LEDs each seeing view sees (the Rust core does the
  whole grid in one call, :meth:`hiball.lab.Lab.coverage`).
- ``--png FILE``: the ceiling in top view with the footprints of the 26 views (§5.3) for
  ``--pose`` and the LEDs each view sees.

A pose is ``X,Y,Z,YAW_DEG[,PITCH_DEG,ROLL_DEG]``: the ball centre in world metres and
``world_from_ball = Rz(yaw) · Ry(pitch) · Rx(roll)`` (z-y'-x'' Tait–Bryan angles, degrees); all
zero angles mean the top lens points straight up and the ball's x axis along world x.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from typing import Any, Sequence

import numpy as np

from ._checks import input_file, interruptible, output_file
from .simulate import seed_int

#: Ball-centre heights for coverage, metres: standing head height and crouching (the defaults of
#: the Rust `CoverageOptions`; a HiBall worn on the head of a 1.8 m person sits at about 1.7 m).
HEIGHTS_M = {"standing": 1.7, "crouching": 1.0}
#: Coverage grid spacing, metres (the Rust default). Finer than the 15.2 cm LED row period, the
#: Rust grid keeps only points with an LED within half a step, so it thins out between rows.
DEFAULT_GRID_STEP_M = 0.25
#: Footprint margin for candidate LEDs, metres (the Rust default: covers LED position errors of a
#: few mm and the optics' nonlinearity at the footprint's edge).
MARGIN_M = 0.05
#: Counts of views for the "at least N views see LEDs" fractions.
AT_LEAST_VIEWS = (1, 3, 5)
#: Distance at which the sensor notes give the typical operating point (2.5 m, 4 integrations
#: before AGC's target was set; `hiball::sensor` module docs), metres.
TYPICAL_RANGE_M = 2.5
#: Clustering tolerance for LED rows/columns when measuring the area under LEDs, metres.
ROW_TOLERANCE_M = 0.01


# --------------------------------------------------------------------------------------- parsing
def parse_pose(text: str) -> dict[str, Any]:
    """``X,Y,Z,YAW_DEG[,PITCH_DEG,ROLL_DEG]`` → ``{"position_m", "quat_xyzw", "yaw_deg",
    "pitch_deg", "roll_deg"}``. Raises :class:`argparse.ArgumentTypeError` (argparse turns it
    into a usage error, exit code 2)."""
    parts = [p.strip() for p in text.split(",")]
    if len(parts) not in (4, 6):
        raise argparse.ArgumentTypeError(
            f"{text!r}: expected X,Y,Z,YAW_DEG or X,Y,Z,YAW_DEG,PITCH_DEG,ROLL_DEG (metres, degrees), got {len(parts)} values"
        )
    try:
        values = [float(p) for p in parts]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: every value must be a number (metres, degrees)") from None
    if not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(f"{text!r}: values must be finite")
    x, y, z, yaw = values[:4]
    pitch, roll = values[4:] if len(values) == 6 else (0.0, 0.0)
    return {"position_m": [x, y, z], "quat_xyzw": quat_from_ypr_deg(yaw, pitch, roll), "yaw_deg": yaw, "pitch_deg": pitch, "roll_deg": roll}


from ..quat import quat_from_ypr_deg  # noqa: E402  (re-exported: the one copy lives in hiball.quat)


def rotation_from_quat(q_xyzw: Any) -> np.ndarray:
    """3×3 rotation matrix of a unit quaternion ``(x, y, z, w)``."""
    from ..quat import quat_to_matrix

    return quat_to_matrix([float(v) for v in q_xyzw])


def _grid_step(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number of metres") from None
    if not (math.isfinite(v) and 0.02 <= v <= 10.0):
        raise argparse.ArgumentTypeError(f"{text!r}: the grid step must lie in 0.02 .. 10 m")
    return v


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "lab",
        help="summarise the simulated lab (ceiling, HiBall, coverage, view footprints)",
        description=__doc__.split("\n\n")[0].replace("``", ""),
        epilog="A pose is X,Y,Z,YAW_DEG[,PITCH_DEG,ROLL_DEG]: the ball centre in world metres and "
        "world_from_ball = Rz(yaw) Ry(pitch) Rx(roll) in degrees; zero angles = top lens up.",
    )
    p.add_argument("--layout", type=input_file, metavar="FILE.toml", help="ceiling layout file (default: the built-in UNC lab)")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    p.add_argument("--coverage", action="store_true", help="add the coverage statistics over standing and crouching poses")
    p.add_argument("--grid-step", type=_grid_step, default=DEFAULT_GRID_STEP_M, metavar="M", help=f"coverage grid spacing, metres (default {DEFAULT_GRID_STEP_M})")
    p.add_argument("--seed", type=seed_int, default=1, metavar="N", help="seed of the lab (true LED errors, optics unit) and of the coverage yaws (default 1)")
    p.add_argument("--png", type=output_file, metavar="FILE", help="draw the ceiling with the 26 view footprints for --pose into FILE (PNG)")
    p.add_argument("--pose", type=parse_pose, metavar="X,Y,Z,YAW_DEG[,PITCH_DEG,ROLL_DEG]", help="ball pose for --png, and print which views see LEDs from it (default: the floor centre at 1.7 m, yaw 0, top lens up)")
    p.set_defaults(func=run)


# ------------------------------------------------------------------------------------ the ceiling
def _clusters(values: np.ndarray, tol: float) -> tuple[np.ndarray, np.ndarray]:
    """Group 1-D coordinates into rows within ``tol``: returns (row centres, row index per value)."""
    order = np.argsort(values)
    v = values[order]
    starts = np.concatenate([[True], np.diff(v) > tol])
    label_sorted = np.cumsum(starts) - 1
    labels = np.empty_like(label_sorted)
    labels[order] = label_sorted
    centres = np.bincount(label_sorted, weights=v) / np.bincount(label_sorted)
    return centres, labels


def _row_extents(centres: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """How far each row's cells reach below and above its centre: halfway to the neighbouring
    row, except across a gap more than twice the gap on the other side (the edge of a panel
    group, a checkerboard hole), where it reaches only as far as on the other side. The outer
    rows mirror their one neighbour; a lone row reaches ``ROW_TOLERANCE_M``."""
    if len(centres) < 2:
        lone = np.full(len(centres), ROW_TOLERANCE_M)
        return lone, lone
    gaps = np.diff(centres)
    below = np.concatenate([[gaps[0]], gaps])
    above = np.concatenate([gaps, [gaps[-1]]])
    reach_below = np.where(below > 2 * above, above, below) / 2
    reach_above = np.where(above > 2 * below, below, above) / 2
    return reach_below, reach_above


def led_cells(positions_xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each LED's cell on the ceiling plane: the LEDs' x and y coordinates fall into columns and
    rows (within 1 cm); an LED's cell reaches halfway to the neighbouring columns and rows
    (:func:`_row_extents`).
    On a panel ceiling the cells of one panel tile its 61 cm square (periods 7.6 cm and 15.2 cm,
    §4.2). Returns ``(cells (N, 4) [x0, y0, x1, y1], cell key (N, 2) int)``."""
    cx, ix = _clusters(positions_xy[:, 0], ROW_TOLERANCE_M)
    cy, iy = _clusters(positions_xy[:, 1], ROW_TOLERANCE_M)
    (bx, ax), (by, ay) = _row_extents(cx), _row_extents(cy)
    cells = np.stack([cx[ix] - bx[ix], cy[iy] - by[iy], cx[ix] + ax[ix], cy[iy] + ay[iy]], axis=1)
    return cells, np.stack([ix, iy], axis=1)


def area_under_leds_m2(positions_xy: np.ndarray) -> float:
    """Area of the union of the LEDs' cells (:func:`led_cells`), m²: the floor area that has LEDs
    overhead. The UNC lab gives 94 × (0.61 m)² ≈ 35.0 m²."""
    cells, keys = led_cells(positions_xy)
    _, first = np.unique(keys, axis=0, return_index=True)
    c = cells[first]
    return float(((c[:, 2] - c[:, 0]) * (c[:, 3] - c[:, 1])).sum())


def panel_rectangles(positions_xy: np.ndarray, panel_of: np.ndarray) -> np.ndarray:
    """Per panel (or strip controller), the bounding box of its LEDs' cells: (P, 4)."""
    cells, _ = led_cells(positions_xy)
    n = int(panel_of.max()) + 1 if len(panel_of) else 0
    out = np.full((n, 4), np.nan)
    out[:, 0] = np.inf
    out[:, 1] = np.inf
    out[:, 2] = -np.inf
    out[:, 3] = -np.inf
    np.minimum.at(out[:, 0], panel_of, cells[:, 0])
    np.minimum.at(out[:, 1], panel_of, cells[:, 1])
    np.maximum.at(out[:, 2], panel_of, cells[:, 2])
    np.maximum.at(out[:, 3], panel_of, cells[:, 3])
    result: np.ndarray = out[np.isfinite(out).all(axis=1)]
    return result


# --------------------------------------------------------------------------------------- the lab
def load_lab(layout: str | None, seed: int) -> tuple[Any, Any, dict[str, Any] | None]:
    """``(ceiling, lab, room)``: the ceiling (built-in or from ``layout``), a lab on it with one
    stationary HiBall (its true optics and the perturbed LED positions are what coverage and
    the footprint drawing use; configured as :func:`hiball.lab.build_lab` does), and the floor
    rectangle of the built-in paths (:func:`hiball.lab.default_room`), or None when no
    rectangle lies wholly under the LEDs (a checkerboard, sparse strips)."""
    from ..lab import Ceiling, Lab, default_room, lab_config
    from ..motion import generated_path

    ceiling = Ceiling.from_file(layout) if layout else Ceiling.unc_default()
    try:
        room: dict[str, Any] | None = default_room(ceiling)
    except ValueError:
        room = None
    (x0, y0), (x1, y1) = ceiling.bounds_xy()
    centre = room["centre_xy"] if room else ((x0 + x1) / 2, (y0 + y1) / 2)
    path = generated_path(
        "stationary", 1.0, int(seed), centre_xy=tuple(centre), floor_min_xy=(x0, y0), floor_max_xy=(x1, y1), ceiling_height_m=ceiling.height_m
    )
    the_lab = Lab(ceiling, [path], json.dumps(lab_config(seed=int(seed))))
    return ceiling, the_lab, room


def summary(ceiling: Any, the_lab: Any, room: dict[str, Any] | None, layout: str | None) -> dict[str, Any]:
    """The lab's figures as a JSON-ready dict (units in the key names)."""
    from ..ball import HiBall
    from ..sensor import Agc, SensorParams, cycle_duration_s, led_on_time_s

    pos = ceiling.positions()
    (x0, y0), (x1, y1) = ceiling.bounds_xy()
    chains = [int(ceiling.chain_length(p)) for p in range(4)]
    panel_of = ceiling.panel_of()
    leds_per_panel = np.bincount(panel_of) if len(panel_of) else np.zeros(0, dtype=int)

    ball = HiBall.design()
    fov = ball.fov_deg()
    views = ball.views
    primary = [bool(v["primary"]) for v in views]
    lens_axes = ball.lens_axes()
    top_lens = int(np.argmax(lens_axes[:, 2]))
    secondary_per_lens = [sum(1 for v in views if v["lens"] == lens and not v["primary"]) for lens in range(len(lens_axes))]
    sep_min, sep_max = ball.primary_separation_deg()
    l2l = ball.lens_to_lepd_m()
    prim_idx = [i for i, p in enumerate(primary) if p]
    sec_idx = [i for i, p in enumerate(primary) if not p]

    config = json.loads(the_lab.config_json())
    params = SensorParams(**config["sensor"])
    agc = Agc(1, params)

    def drive(distance_m: float) -> dict[str, Any]:
        current_a, integrations = agc.drive_for(0, distance_m)
        cycle_s = cycle_duration_s(params, integrations, current_a)
        return {
            "distance_m": float(distance_m),
            "led_current_a": float(current_a),
            "integrations": int(integrations),
            "cycle_s": float(cycle_s),
            "led_on_s": float(led_on_time_s(params, integrations, current_a)),
            "cycles_per_s": float(1.0 / cycle_s),
        }

    overhead_m = ceiling.height_m - HEIGHTS_M["standing"]
    return {
        "leds": len(ceiling),
        "panels": int(ceiling.panels),
        "views": len(views),
        "primary_views": sum(primary),
        "max_view_fov_deg": float(fov.max()),
        "ceiling_height_m": float(ceiling.height_m),
        "ceiling": {
            "name": ceiling.name,
            "layout_file": os.path.abspath(layout) if layout else None,
            "leds": len(ceiling),
            "panels": int(ceiling.panels),
            "leds_per_panel_min": int(leds_per_panel.min()) if len(leds_per_panel) else 0,
            "leds_per_panel_max": int(leds_per_panel.max()) if len(leds_per_panel) else 0,
            "ports": len(chains),
            "chain_lengths": chains,
            "bounds_min_xy_m": [float(x0), float(y0)],
            "bounds_max_xy_m": [float(x1), float(y1)],
            "size_xy_m": [float(x1 - x0), float(y1 - y0)],
            "height_m": float(ceiling.height_m),
            "area_under_leds_m2": area_under_leds_m2(pos[:, :2]),
            "led_error_sigma_m": float(config["led_error_sigma_m"]),
        },
        "hiball": {
            "views": len(views),
            "primary_views": sum(primary),
            "secondary_views": len(views) - sum(primary),
            "top_lens": top_lens,
            "secondary_views_top_lens": secondary_per_lens[top_lens],
            "secondary_views_per_other_lens": sorted({n for i, n in enumerate(secondary_per_lens) if i != top_lens}),
            "min_view_fov_deg": float(fov.min()),
            "max_view_fov_deg": float(fov.max()),
            "primary_fov_deg": [float(fov[prim_idx].min()), float(fov[prim_idx].max())],
            "secondary_fov_deg": [float(fov[sec_idx].min()), float(fov[sec_idx].max())] if sec_idx else [],
            "primary_separation_deg": [float(sep_min), float(sep_max)],
            "lenses": len(lens_axes),
            "lens_aperture_diameter_m": float(2 * ball.lens_aperture_radius_m().max()),
            "lens_centre_radius_m": float(np.linalg.norm(ball.lens_centres(), axis=1).max()),
            "lepds": len(ball.lepd_centres()),
            "lepd_active_side_m": float(ball.lepd_active_side_m),
            "primary_lens_to_lepd_m": [float(l2l[prim_idx].min()), float(l2l[prim_idx].max())],
            "secondary_lens_to_lepd_m": [float(l2l[sec_idx].min()), float(l2l[sec_idx].max())] if sec_idx else [],
        },
        "room": None
        if room is None
        else {
            "floor_min_xy_m": [float(v) for v in room["floor_min_xy"]],
            "floor_max_xy_m": [float(v) for v in room["floor_max_xy"]],
            "size_xy_m": [float(room["floor_max_xy"][i] - room["floor_min_xy"][i]) for i in range(2)],
            "centre_xy_m": [float(v) for v in room["centre_xy"]],
        },
        "sensor": {
            "agc_target_strength": float(params.get("agc_target_strength")),
            "straight_up_standing": drive(max(overhead_m, 0.1)),
            "typical": drive(TYPICAL_RANGE_M),
        },
    }


def _stats(values: np.ndarray) -> dict[str, float]:
    if values.size == 0:
        return {k: float("nan") for k in ("min", "p5", "p50", "p95", "max", "mean")}
    p5, p50, p95 = np.percentile(values, [5, 50, 95])
    return {"min": float(values.min()), "p5": float(p5), "p50": float(p50), "p95": float(p95), "max": float(values.max()), "mean": float(values.mean())}


def coverage(the_lab: Any, grid_step_m: float, seed: int) -> dict[str, Any]:
    """Coverage over the grid (one Rust call, timed): per height, the distribution of the number
    of views that see at least one LED and of the LEDs each seeing view sees."""
    options = {"heights_m": list(HEIGHTS_M.values()), "grid_step_m": grid_step_m, "seed": int(seed), "inset_m": 0.0, "margin_m": MARGIN_M}
    started = time.perf_counter()
    positions, _yaw, counts = the_lab.coverage(json.dumps(options))
    wall_s = time.perf_counter() - started
    counts = np.asarray(counts)
    n_views = counts.shape[1]
    heights = []
    for label, z in HEIGHTS_M.items():
        rows = np.isclose(positions[:, 2], z)
        c = counts[rows]
        seeing = (c > 0).sum(axis=1)
        per_view = c[c > 0]
        heights.append(
            {
                "label": label,
                "height_m": z,
                "poses": int(rows.sum()),
                "views_seeing": dict(_stats(seeing), histogram=np.bincount(seeing, minlength=n_views + 1).astype(int).tolist()),
                "leds_per_seeing_view": _stats(per_view),
                "leds_per_pose": _stats(c.sum(axis=1)),
                "fraction_at_least_views": {str(n): float((seeing >= n).mean()) if len(seeing) else float("nan") for n in AT_LEAST_VIEWS},
            }
        )
    return {"grid_step_m": grid_step_m, "seed": int(seed), "margin_m": MARGIN_M, "poses": int(len(positions)), "wall_s": wall_s, "heights": heights}


def default_pose(ceiling: Any, room: dict[str, Any] | None) -> dict[str, Any]:
    """The floor centre of the built-in paths (else the middle of the LEDs) at standing head
    height, yaw 0, top lens up."""
    if room is not None:
        cx, cy = room["centre_xy"]
    else:
        (x0, y0), (x1, y1) = ceiling.bounds_xy()
        cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    return parse_pose(f"{cx!r},{cy!r},{HEIGHTS_M['standing']!r},0")


def seen_leds(the_lab: Any, pose: dict[str, Any]) -> list[np.ndarray]:
    """The LED ids each of the 26 views sees from ``pose``, by the lab's true optics and true LED
    positions. Candidates are the LEDs in each view's footprint box (design pinhole, enlarged by
    the margin), as in :meth:`Lab.views_seeing`, so the counts agree with it."""
    from ..lab import view_footprints

    ceiling = the_lab.ceiling
    optics = the_lab.true_optics()
    leds_world = the_lab.true_led_positions()
    t = np.asarray(pose["position_m"], dtype=float)
    world_from_ball = rotation_from_quat(pose["quat_xyzw"])
    boxes = view_footprints(the_lab.camera_model("design-pinhole"), pose["position_m"], pose["quat_xyzw"], ceiling.height_m)
    out: list[np.ndarray] = []
    for v, quad in enumerate(boxes):
        if not np.isfinite(quad).all():
            out.append(np.zeros(0, dtype=int))
            continue
        cand = np.asarray(ceiling.leds_in_box(quad.min(axis=0) - MARGIN_M, quad.max(axis=0) + MARGIN_M), dtype=int)
        if cand.size == 0:
            out.append(cand)
            continue
        in_ball = (leds_world[cand] - t) @ world_from_ball  # rows: R^T (p - t)
        uv, _, _ = optics.image(v, np.ascontiguousarray(in_ball))
        out.append(np.sort(cand[np.isfinite(uv[:, 0])]))
    return out


def draw(path: str, ceiling: Any, the_lab: Any, room: dict[str, Any] | None, pose: dict[str, Any], layout: str | None) -> dict[str, Any]:
    """Draw the footprints PNG for ``pose``; returns what was drawn (JSON-ready)."""
    from .. import plots
    from ..ball import HiBall
    from ..lab import view_footprints

    seen = seen_leds(the_lab, pose)
    counts = np.array([len(s) for s in seen])
    check = np.asarray(the_lab.views_seeing(pose["position_m"], pose["quat_xyzw"], margin_m=MARGIN_M))
    if not np.array_equal(counts, check):  # both come from the same truth; a mismatch is a bug
        raise RuntimeError(f"seen-LED sets {counts.tolist()} disagree with Lab.views_seeing {check.tolist()}")
    camera = the_lab.camera_model("calibrated")
    quads = view_footprints(camera, pose["position_m"], pose["quat_xyzw"], ceiling.height_m)
    primary = [bool(v["primary"]) for v in HiBall.design().views]
    pos = ceiling.positions()
    r = rotation_from_quat(pose["quat_xyzw"])
    heading = r[:2, 0]
    heading = heading / np.linalg.norm(heading) if np.linalg.norm(heading) > 1e-6 else np.array([1.0, 0.0])
    n_seeing = int((counts > 0).sum())
    x, y, z = pose["position_m"]
    angles = f"yaw {pose['yaw_deg']:g}°"
    if pose["pitch_deg"] or pose["roll_deg"]:
        angles += f", pitch {pose['pitch_deg']:g}°, roll {pose['roll_deg']:g}°"
    else:
        angles += ", top lens up"
    title = f"HiBall at ({x:.2f}, {y:.2f}, {z:.2f}) m, {angles}\n{n_seeing} of {len(counts)} views see LEDs ({int(counts.sum())} LED images in all)"
    source = os.path.basename(layout) if layout else "built-in"
    subtitle = (
        f"{ceiling.name} ({source}): {len(ceiling):,} LEDs at {ceiling.height_m:g} m, seen from below in top view. "
        "Footprints: the LEPD corners through the calibrated camera model onto the ceiling plane (§5.3); "
        "seen LEDs: imaged onto the view's LEPD by the unit's true optics from the true LED positions. Labels are view ids."
    )
    rects = panel_rectangles(pos[:, :2], ceiling.panel_of())
    sides = np.stack([rects[:, 2] - rects[:, 0], rects[:, 3] - rects[:, 1]], axis=1)
    panel_like = bool(len(sides)) and bool(np.all(np.abs(sides - 0.61) < 0.02))
    info = plots.draw_view_footprints(
        path,
        led_xy=pos[:, :2],
        footprints=quads,
        primary=primary,
        seen=seen,
        ball_xy=(x, y),
        heading_xy=heading,
        title=title,
        subtitle=subtitle,
        panel_rects=rects,
        panel_label="61 cm panel" if panel_like else "LED controller (strip or panel)",
        floor_rect=(room["floor_min_xy"], room["floor_max_xy"]) if room else None,
    )
    return {"file": os.path.abspath(path), "views_seeing": n_seeing, "leds_seen_per_view": counts.astype(int).tolist(), **info}


# ---------------------------------------------------------------------------------------- output
def _range(lo: float, hi: float, fmt: str, unit: str) -> str:
    return f"{lo:{fmt}}{unit}" if abs(hi - lo) < 1e-12 else f"{lo:{fmt}} .. {hi:{fmt}}{unit}"


def _span(lo_hi: Sequence[float], fmt: str, unit: str) -> str:
    return _range(lo_hi[0], lo_hi[1], fmt, unit)


def format_summary(s: dict[str, Any]) -> str:
    c, h, room, sen = s["ceiling"], s["hiball"], s["room"], s["sensor"]
    mm = 1e3
    src = c["layout_file"] or "built-in"
    lines = [
        f"hiball lab: {c['name']} ({src})",
        "",
        "Ceiling (§4.2)",
        f"  LEDs              {c['leds']:,} in {c['panels']} panels/controllers ({_range(c['leds_per_panel_min'], c['leds_per_panel_max'], 'd', '')} LEDs each)",
        f"  ports             {c['ports']}, daisy chains of {', '.join(str(n) for n in c['chain_lengths'])} panels",
        f"  LED extent        x {c['bounds_min_xy_m'][0]:.3f} .. {c['bounds_max_xy_m'][0]:.3f} m, y {c['bounds_min_xy_m'][1]:.3f} .. {c['bounds_max_xy_m'][1]:.3f} m"
        f" ({c['size_xy_m'][0]:.2f} m x {c['size_xy_m'][1]:.2f} m)",
        f"  height            {c['height_m']:.2f} m above the floor",
        f"  area under LEDs   {c['area_under_leds_m2']:.1f} m²",
        f"  true LED error    {c['led_error_sigma_m'] * mm:.1f} mm per axis (σ, the simulated lab's)",
        "",
        "HiBall (§4.1)",
        f"  views             {h['views']}: {h['primary_views']} primary, {h['secondary_views']} secondary "
        f"({h['secondary_views_top_lens']} through the top lens, {'/'.join(map(str, h['secondary_views_per_other_lens']))} through each other lens)",
        f"  field of view     {h['min_view_fov_deg']:.2f}° .. {h['max_view_fov_deg']:.2f}° per view (primary {_span(h['primary_fov_deg'], '.2f', '°')}, "
        f"secondary {_span(h['secondary_fov_deg'], '.2f', '°')}); max {'under' if h['max_view_fov_deg'] < 6 else 'NOT under'} 6°",
        f"  primary spacing   {_span(h['primary_separation_deg'], '.1f', '°')} between neighbouring primary axes (paper: 57°)",
        f"  lenses            {h['lenses']}, aperture {h['lens_aperture_diameter_m'] * mm:.1f} mm across, centres {h['lens_centre_radius_m'] * mm:.1f} mm from the ball centre",
        f"  LEPDs             {h['lepds']}, active area {h['lepd_active_side_m'] * mm:.1f} mm square; lens to LEPD "
        f"{_span([v * mm for v in h['primary_lens_to_lepd_m']], '.1f', ' mm')} (primary), {_span([v * mm for v in h['secondary_lens_to_lepd_m']], '.1f', ' mm')} (secondary)",
        "",
        "Floor of the built-in motion paths",
        (
            f"  x {room['floor_min_xy_m'][0]:.2f} .. {room['floor_max_xy_m'][0]:.2f} m, y {room['floor_min_xy_m'][1]:.2f} .. {room['floor_max_xy_m'][1]:.2f} m"
            f" ({room['size_xy_m'][0]:.2f} m x {room['size_xy_m'][1]:.2f} m), centre ({room['centre_xy_m'][0]:.2f}, {room['centre_xy_m'][1]:.2f}) m"
            if room
            else "  none: no rectangle at least 3.1 m on a side lies wholly under the LEDs"
        ),
        "",
        f"Sensor cycle (§5.2: dark-light-dark at the drive AGC picks, target strength {sen['agc_target_strength']:,.0f})",
    ]
    for label, d in (("LED straight above a standing user", sen["straight_up_standing"]), ("LED at the typical range", sen["typical"])):
        lines.append(
            f"  {label + ' (' + format(d['distance_m'], '.2f') + ' m):':46s}{d['led_current_a']:.2f} A x {d['integrations']} integration{'s' if d['integrations'] != 1 else ''}"
            f" -> {d['cycle_s'] * 1e6:.0f} µs per cycle ({d['cycles_per_s']:,.0f}/s), LED on {d['led_on_s'] * 1e6:.0f} µs"
        )
    return "\n".join(lines)


def format_coverage(cov: dict[str, Any]) -> str:
    hs = cov["heights"]
    head = [f"{h['label']} {h['height_m']:.1f} m" for h in hs]
    w = max(16, *(len(x) + 2 for x in head))
    lines = [
        f"Coverage: {' + '.join(str(h['poses']) for h in hs)} poses on a {cov['grid_step_m']:g} m grid under the ceiling, random yaw (seed {cov['seed']}),",
        f"top lens up; true optics and true LED positions; computed in {cov['wall_s'] * 1e3:.0f} ms",
        "",
        f"{'':34s}" + "".join(f"{x:>{w}s}" for x in head),
    ]

    def row(name: str, key: str, stat: str, fmt: str) -> None:
        lines.append(f"{name:34s}" + "".join(f"{h[key][stat]:>{w}{fmt}}" for h in hs))

    lines.append("views seeing >= 1 LED, per pose")
    for stat, name in (("min", "min"), ("p5", "5th percentile"), ("p50", "median"), ("p95", "95th percentile"), ("max", "max"), ("mean", "mean")):
        row(f"  {name}", "views_seeing", stat, ".1f" if stat == "mean" else ".0f")
    lines.append("LEDs per seeing view")
    for stat, name in (("mean", "mean"), ("p5", "5th percentile"), ("p50", "median"), ("p95", "95th percentile"), ("max", "max")):
        row(f"  {name}", "leds_per_seeing_view", stat, ".1f")
    lines.append("LEDs seen per pose (all views)")
    for stat, name in (("p5", "5th percentile"), ("p50", "median"), ("p95", "95th percentile")):
        row(f"  {name}", "leds_per_pose", stat, ".0f")
    lines.append("poses where at least N views see LEDs")
    for n in AT_LEAST_VIEWS:
        lines.append(f"  N = {n:<30d}" + "".join(f"{100 * h['fraction_at_least_views'][str(n)]:>{w - 1}.1f}%" for h in hs))
    lines.append("")
    lines.append("histogram: views seeing LEDs (share of poses)")
    hist = [np.asarray(h["views_seeing"]["histogram"], dtype=float) / max(1, h["poses"]) for h in hs]
    used = np.nonzero(np.sum(hist, axis=0))[0]
    bar_w = 22
    if used.size:
        peak = max(float(x.max()) for x in hist)
        lines.append("  views  " + "".join(f"{x:<{bar_w + 8}s}" for x in head))
        for k in range(int(used.min()), int(used.max()) + 1):
            cells = []
            for x in hist:
                bar = "#" * int(round(bar_w * x[k] / peak)) if peak > 0 else ""
                cells.append(f"{100 * x[k]:5.1f}% {bar:<{bar_w}s} ")
            lines.append(f"  {k:5d}  " + "".join(cells))
    return "\n".join(lines)


def _finite(obj: Any) -> Any:
    """NaN/inf (e.g. statistics of an empty set) → None, so the output is strict JSON."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    return obj


def run(args: argparse.Namespace) -> int:
    ceiling, the_lab, room = load_lab(args.layout, args.seed)
    report = summary(ceiling, the_lab, room, args.layout)
    texts = [format_summary(report)]
    if args.coverage:
        report["coverage"] = interruptible(coverage, the_lab, args.grid_step, args.seed)
        texts.append(format_coverage(report["coverage"]))
    pose = args.pose if args.pose is not None else default_pose(ceiling, room)
    if args.pose is not None or args.png:
        counts = np.asarray(the_lab.views_seeing(pose["position_m"], pose["quat_xyzw"], margin_m=MARGIN_M))
        report["pose"] = {
            "position_m": [float(v) for v in pose["position_m"]],
            "quat_xyzw": [float(v) for v in pose["quat_xyzw"]],
            "yaw_deg": pose["yaw_deg"],
            "pitch_deg": pose["pitch_deg"],
            "roll_deg": pose["roll_deg"],
            "views_seeing": int((counts > 0).sum()),
            "leds_seen_per_view": counts.astype(int).tolist(),
        }
        seeing = [f"{v}:{n}" for v, n in enumerate(counts) if n]
        x, y, z = pose["position_m"]
        texts.append(
            f"At ({x:.2f}, {y:.2f}, {z:.2f}) m, yaw {pose['yaw_deg']:g}°, pitch {pose['pitch_deg']:g}°, roll {pose['roll_deg']:g}°: "
            f"{int((counts > 0).sum())} of {len(counts)} views see LEDs (view:LEDs {' '.join(seeing) or 'none'})"
        )
    if args.png:
        from .._hiball import identity_for_ceiling
        from ..fileio import stamped

        with stamped(json.loads(identity_for_ceiling(ceiling, int(args.seed)))):
            report["png"] = draw(args.png, ceiling, the_lab, room, pose, args.layout)
        texts.append(f"wrote {args.png}")
    if args.json:
        print(json.dumps(_finite(report), allow_nan=False))
    else:
        print("\n\n".join(texts))
    return 0
