"""Drawing helpers (matplotlib, Agg backend): figures are written atomically — to a temporary
file beside the target, then moved over it with :func:`os.replace` — so a reader never sees a
half-written PNG.

- :func:`save_figure` — write any figure atomically.
- :func:`draw_view_footprints` — the ceiling from below, in top view (world x/y, metres, equal
  aspect), with the footprints of the 26 views (paper §5.3: the four LEPD corners projected
  through each view onto the ceiling plane) and the LEDs each view sees (``hiball lab --png``).
"""

from __future__ import annotations

import colorsys
import os
import textwrap
from collections.abc import Sequence
from typing import Any

import matplotlib

matplotlib.use("Agg")  # no display: files only (must precede pyplot)

import matplotlib.patheffects as path_effects  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Circle, Patch, Polygon, Rectangle  # noqa: E402

from . import fileio  # noqa: E402

__all__ = ["save_figure", "view_colours", "draw_view_footprints", "clip_polygon_to_box"]


def save_figure(fig: Figure, path: str | os.PathLike[str], dpi: int = 150) -> None:
    """Write ``fig`` as a PNG to ``path`` atomically (:func:`hiball.fileio.save_figure`). Raises
    :class:`OSError` naming the path when it cannot be written."""
    fileio.save_figure(fig, path, dpi=dpi)


def view_colours(primary: Sequence[bool]) -> list[tuple[float, float, float]]:
    """One RGB colour per view: primary views in a cool family (cyan → blue → violet), secondary
    views in a warm one (red → orange → gold), neighbouring ids alternating in lightness so
    that overlapping footprints stay distinguishable."""
    prim = [i for i, p in enumerate(primary) if p]
    sec = [i for i, p in enumerate(primary) if not p]
    out: list[tuple[float, float, float]] = [(0.0, 0.0, 0.0)] * len(primary)
    for k, i in enumerate(prim):
        hue = 0.50 + 0.25 * k / max(1, len(prim) - 1)
        out[i] = colorsys.hls_to_rgb(hue, 0.38 if k % 2 else 0.45, 0.85)
    for k, i in enumerate(sec):
        hue = (-0.03 + 0.16 * k / max(1, len(sec) - 1)) % 1.0
        out[i] = colorsys.hls_to_rgb(hue, 0.40 if k % 2 else 0.50, 0.90)
    return out


def clip_polygon_to_box(poly: np.ndarray, lo: Sequence[float], hi: Sequence[float]) -> np.ndarray:
    """Sutherland–Hodgman clip of a polygon ``(K, 2)`` to the box ``[lo, hi]``; returns the
    clipped polygon ``(M, 2)`` (``M == 0`` when nothing is inside)."""
    pts = [tuple(p) for p in np.asarray(poly, dtype=float)]
    for axis in (0, 1):
        for bound, keep_below in ((lo[axis], False), (hi[axis], True)):
            def inside(p: tuple[float, ...]) -> bool:
                return p[axis] <= bound if keep_below else p[axis] >= bound

            out: list[tuple[float, ...]] = []
            for j, cur in enumerate(pts):
                prev = pts[j - 1]
                if inside(cur):
                    if not inside(prev):
                        out.append(_cross(prev, cur, axis, bound))
                    out.append(cur)
                elif inside(prev):
                    out.append(_cross(prev, cur, axis, bound))
            pts = out
            if not pts:
                return np.zeros((0, 2))
    return np.array(pts, dtype=float)


def _cross(a: tuple[float, ...], b: tuple[float, ...], axis: int, bound: float) -> tuple[float, float]:
    t = (bound - a[axis]) / (b[axis] - a[axis])
    return (a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1]))


def _centroid(poly: np.ndarray) -> np.ndarray:
    """Area centroid of a simple polygon (vertex mean if degenerate)."""
    x, y = poly[:, 0], poly[:, 1]
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    cross = x * yn - xn * y
    area = cross.sum() / 2
    if abs(area) < 1e-12:
        mean: np.ndarray = poly.mean(axis=0)
        return mean
    result: np.ndarray = np.array([((x + xn) * cross).sum(), ((y + yn) * cross).sum()]) / (6 * area)
    return result


def draw_view_footprints(
    path: str | os.PathLike[str],
    *,
    led_xy: np.ndarray,
    footprints: np.ndarray,
    primary: Sequence[bool],
    seen: Sequence[np.ndarray],
    ball_xy: Sequence[float],
    heading_xy: Sequence[float] | np.ndarray,
    title: str,
    subtitle: str = "",
    panel_rects: np.ndarray | None = None,
    floor_rect: tuple[Sequence[float], Sequence[float]] | None = None,
    margin_m: float = 0.45,
    small_m: float = 0.15,
    panel_label: str = "panel",
) -> dict[str, Any]:
    """Draw the ceiling in top view with the 26 view footprints and write a PNG to ``path``.

    ``led_xy`` (N, 2) LED positions; ``footprints`` (26, 4, 2) ceiling-plane corners, NaN for
    views that do not reach the ceiling; ``primary`` (26,) flags; ``seen[v]`` the LED ids view
    ``v`` sees; ``ball_xy`` and ``heading_xy`` (a unit vector, the ball's x axis in the floor
    plane) mark the ball; ``panel_rects`` (P, 4) ``[x0, y0, x1, y1]`` panels drawn faintly
    (``panel_label`` in the legend);
    ``floor_rect`` ``(min_xy, max_xy)`` the floor of the built-in paths, dashed. ``title`` may
    have several lines ("\\n"); ``subtitle`` is wrapped to the figure's width. The axes show
    the LEDs' extent plus ``margin_m`` (and the ball); footprints are clipped to it. A footprint
    whose corners lie within ``small_m`` of its centre is labelled just outside it.

    Returns ``{"drawn_views": [...], "off_plot_views": [...], "no_footprint_views": [...]}``.
    """
    led_xy = np.asarray(led_xy, dtype=float)
    footprints = np.asarray(footprints, dtype=float)
    colours = view_colours(primary)
    lo = led_xy.min(axis=0) - margin_m
    hi = led_xy.max(axis=0) + margin_m
    lo = np.minimum(lo, np.asarray(ball_xy) - margin_m)
    hi = np.maximum(hi, np.asarray(ball_xy) + margin_m)
    span = hi - lo
    shapes: dict[int, np.ndarray] = {}
    off_plot, missing = [], []
    for v, quad in enumerate(footprints):
        if not np.isfinite(quad).all():
            missing.append(v)
            continue
        clipped = clip_polygon_to_box(quad, lo, hi)
        if len(clipped) < 3:
            off_plot.append(v)
        else:
            shapes[v] = clipped
    notes = []
    if missing:
        notes.append("No footprint (the view looks below the ceiling plane): views " + ", ".join(map(str, missing)) + ".")
    if off_plot:
        notes.append("Footprint beyond the plot: views " + ", ".join(map(str, off_plot)) + ".")
    n_handles = 5 + (panel_rects is not None) + (floor_rect is not None)
    legend_cols = 3
    legend_rows = -(-n_handles // legend_cols)

    # Axes sized to the data's aspect, about 9 inches on the longer side; a header above it for
    # the title and the wrapped subtitle, margins for the tick labels (all in inches).
    scale = 9.0 / max(span)
    ax_w, ax_h = span[0] * scale, span[1] * scale
    left_in, right_in = 0.75, 0.25
    legend_in = 0.1 + 0.18 * legend_rows
    bottom_in = 0.55 + legend_in + 0.17 * len(notes) + 0.08
    fig_w = max(7.0, ax_w + left_in + right_in)
    title_lines = title.split("\n")
    sub_lines = textwrap.wrap(subtitle, width=int(fig_w * 15)) if subtitle else []
    header_in = 0.2 + 0.27 * len(title_lines) + 0.17 * len(sub_lines) + 0.15
    fig_h = ax_h + header_in + bottom_in
    fig = plt.figure(figsize=(fig_w, fig_h))
    ax_left = (left_in + (fig_w - ax_w - left_in - right_in) / 2) / fig_w
    ax = fig.add_axes((ax_left, bottom_in / fig_h, ax_w / fig_w, ax_h / fig_h))
    ax_mid = ax_left + ax_w / fig_w / 2
    ax.set_facecolor("#fbfbfb")

    if panel_rects is not None:
        for x0, y0, x1, y1 in np.asarray(panel_rects, dtype=float):
            ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, facecolor="#eeeeee", edgecolor="#d4d4d4", linewidth=0.5, zorder=0))
    if floor_rect is not None:
        (fx0, fy0), (fx1, fy1) = floor_rect
        ax.add_patch(Rectangle((fx0, fy0), fx1 - fx0, fy1 - fy0, fill=False, edgecolor="#7a7a7a", linestyle=(0, (5, 4)), linewidth=0.9, zorder=1))

    ax.scatter(led_xy[:, 0], led_xy[:, 1], s=1.6, c="#9a9a9a", linewidths=0, zorder=2)

    outline = [path_effects.withStroke(linewidth=2.6, foreground="white")]
    for v in sorted(shapes, key=lambda v: bool(primary[v])):  # primaries on top
        col = colours[v]
        z = 4 if primary[v] else 3
        ax.add_patch(Polygon(footprints[v], closed=True, facecolor=(*col, 0.16), edgecolor=col, linewidth=1.4 if primary[v] else 1.0, zorder=z))
        ids = np.asarray(seen[v], dtype=int)
        if ids.size:
            ax.scatter(led_xy[ids, 0], led_xy[ids, 1], s=16, color=col, edgecolors="black", linewidths=0.4, zorder=6)

    # Labels: inside large footprints; beside small ones (so they do not hide the LEDs), at the
    # free spot — farthest from the other footprints, the labels placed so far and the ball —
    # with a short leader line in the view's colour.
    taken = [np.asarray(ball_xy, dtype=float)] + [c for c in (_centroid(q) for q in shapes.values())]
    for v in sorted(shapes, key=lambda v: float(np.ptp(shapes[v], axis=0).max())):
        clipped = shapes[v]
        col = colours[v]
        dark = tuple(0.7 * c for c in col)
        centre = _centroid(clipped)
        radius = float(np.max(np.linalg.norm(clipped - centre, axis=1)))
        spot = centre
        if radius < small_m:
            others = [t for t in taken if np.linalg.norm(t - centre) > 1e-9]
            best, best_score = centre, -np.inf
            for ang in np.linspace(0, 2 * np.pi, 16, endpoint=False):
                cand = centre + (radius + 0.1) * np.array([np.cos(ang), np.sin(ang)])
                if not (lo[0] + 0.1 < cand[0] < hi[0] - 0.1 and lo[1] + 0.1 < cand[1] < hi[1] - 0.1):
                    continue
                score = min((float(np.linalg.norm(cand - t)) for t in others), default=1.0)
                if score > best_score + 1e-9:
                    best, best_score = cand, score
            spot = best
            edge = centre + (spot - centre) * (radius / max(float(np.linalg.norm(spot - centre)), 1e-9))
            ax.plot([edge[0], spot[0] - 0.35 * (spot[0] - edge[0])], [edge[1], spot[1] - 0.35 * (spot[1] - edge[1])], color=col, linewidth=0.7, zorder=5)
        taken.append(spot)
        ax.text(float(spot[0]), float(spot[1]), str(v), ha="center", va="center", fontsize=8.5 if primary[v] else 7.5, fontweight="bold", color=dark, zorder=7, path_effects=outline)

    # The ball: a ring (drawn under the footprints, so the overhead view stays visible inside
    # it) and an arrow along its x axis.
    bx, by = ball_xy
    hx, hy = heading_xy
    ring_m = 0.12
    ax.add_patch(Circle((bx, by), ring_m, facecolor="none", edgecolor="black", linewidth=1.4, zorder=2.5))
    ax.annotate(
        "", xy=(bx + (ring_m + 0.3) * hx, by + (ring_m + 0.3) * hy), xytext=(bx + ring_m * hx, by + ring_m * hy),
        arrowprops=dict(arrowstyle="-|>", color="black", linewidth=1.3, shrinkA=0, shrinkB=0), zorder=2.5,
    )

    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")
    ax.set_xlabel("world x (m)")
    ax.set_ylabel("world y (m)")
    ax.grid(True, color="#e2e2e2", linewidth=0.5, zorder=-1)
    ax.set_axisbelow(True)
    top = 1.0 - 0.2 / fig_h
    for line in title_lines:
        fig.text(0.5, top, line, ha="center", va="top", fontsize=11.5, fontweight="bold")
        top -= 0.27 / fig_h
    for line in sub_lines:
        fig.text(0.5, top - 0.03 / fig_h, line, ha="center", va="top", fontsize=8.5, color="#444444")
        top -= 0.17 / fig_h

    p_col = colours[next(i for i, p in enumerate(primary) if p)]
    s_col = colours[next(i for i, p in enumerate(primary) if not p)]
    handles = [
        Patch(facecolor=(*p_col, 0.2), edgecolor=p_col, label="primary view footprint"),
        Patch(facecolor=(*s_col, 0.2), edgecolor=s_col, label="secondary view footprint"),
        Line2D([], [], linestyle="none", marker="o", markersize=5, markerfacecolor="#bbbbbb", markeredgecolor="black", markeredgewidth=0.4, label="LED seen (view's colour)"),
        Line2D([], [], linestyle="none", marker="o", markersize=2.5, color="#9a9a9a", label="LED"),
        Line2D([], [], linestyle="none", marker="o", markersize=9, markerfacecolor="none", markeredgecolor="black", label="HiBall (arrow: its x axis)"),
    ]
    if panel_rects is not None:
        handles.append(Patch(facecolor="#eeeeee", edgecolor="#d4d4d4", label=panel_label))
    if floor_rect is not None:
        handles.append(Line2D([], [], color="#7a7a7a", linestyle=(0, (5, 4)), label="floor of built-in paths"))
    legend_top_in = bottom_in - 0.55  # below the x axis label
    fig.legend(handles=handles, loc="upper center", bbox_to_anchor=(ax_mid, legend_top_in / fig_h), ncol=legend_cols, fontsize=7.5, frameon=False, handlelength=2.4, columnspacing=1.4)
    for k, line in enumerate(notes):
        fig.text(ax_mid, (legend_top_in - legend_in - 0.17 * k) / fig_h, line, ha="center", va="top", fontsize=7.5, color="#444444")
    save_figure(fig, path)
    plt.close(fig)
    return {"drawn_views": sorted(shapes), "off_plot_views": off_plot, "no_footprint_views": missing}
