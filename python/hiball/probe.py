"""The digitising probe and the accuracy experiment (paper §6.1.3).

The paper's probe is "a rigid plastic, pencil-like object with a pointed steel tip" with a HiBall
at its end and a button (§6.1.1, §6.1.3, figure 14). Its accuracy experiment, rebuilt here:

1. **Pivot calibration.** The tip is held in one of the coupon's dimples and the probe pivoted
   about it "while collecting several seconds of pose data"; the tip offset in the ball frame
   ``t`` and the pivot point in the world ``d`` are found by linear least squares from the
   *estimated* poses ``(R_k, p_k)``: every pose must put the tip on the pivot,
   ``R_k t + p_k = d``, i.e. ``[R_k  -I] [t; d] = -p_k``, stacked over all poses
   (:func:`pivot_calibrate`).
2. **The Boeing coupon.** An aluminium plate with 27 holes on 1.5 in (38.1 mm) centres, 3 × 9,
   milled to 1/1000 in: 26 conical dimples, and the centre one (hole 14) drilled through, the
   mount. The tip is placed in each dimple in turn and the pose sampled when the button is pressed; the tip
   positions, computed with the *calibrated* offset, are fitted with a least-squares 6-D (rigid)
   transformation to the ideal plane of holes, and the distances left are the tip errors
   (:func:`fit_coupon`). The paper: 0.5 mm mean.

The simulated session (:func:`coupon_session`) is one motion path at 1 kHz (the rate of the
paper's simulation paths, §6.2.2): the probe held still in the pivot dimple while the tracker
converges, pivoted round a cone, then moved from dimple to dimple (lifted, carried, lowered), held
in each at a natural tilt while the button is pressed. The hand is not a machine: a physiological
tremor rotates the probe about its seated tip and the tip plays a little in its dimple.
:func:`run_coupon` tracks the session in the simulated lab (:mod:`hiball.lab`) and scores it;
:func:`contributions` measures what limits the result.

Frames: the coupon frame has its origin at the mount hole's point, x along the 9-hole rows, y
across them, z up out of the plate. Hole ``k`` (1-based, as the paper numbers them) is row
``(k-1) // 9``, column ``(k-1) % 9``.

Example::

    from hiball import probe
    result = probe.run_coupon(seed=1)
    print(result["mean_error_mm"], result["max_error_mm"], result["pivot"]["residual_rms_mm"])
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from . import metrics

__all__ = [
    "COUPON_COLUMNS",
    "COUPON_PITCH_M",
    "COUPON_ROWS",
    "MOUNT_HOLE",
    "PAPER_MEAN_ERROR_MM",
    "PRESS_HOLD_S",
    "RATE_HZ",
    "TABLE_HEIGHT_M",
    "TIP_IN_BALL_M",
    "TIP_PLAY_M",
    "TREMOR_RAD",
    "Session",
    "contributions",
    "coupon_holes",
    "coupon_session",
    "fit_coupon",
    "pivot_calibrate",
    "pivot_motion",
    "probe_quaternions",
    "run_coupon",
    "sample_presses",
    "tip_in_world",
]

#: The probe tip in the ball frame, metres: 0.18 m along the ball's −z (chosen: the paper's probe
#: is "pencil-like", figure 14, and a pencil is about 0.18 m long; along −z because the ball's z
#: points up through its top lens, so a probe held upright looks at the ceiling with the central
#: view, the way the HiBall is meant to be worn).
TIP_IN_BALL_M = np.array([0.0, 0.0, -0.18])
#: Dimple spacing: 1.5 in (§6.1.3), metres.
COUPON_PITCH_M = 1.5 * 0.0254
#: The coupon's 27 holes: 3 rows of 9 (§6.1.3, figure 15).
COUPON_ROWS = 3
COUPON_COLUMNS = 9
#: The centre hole, drilled through to mount the coupon (§6.1.3): it has no dimple to seat the
#: tip, so the session measures the other 26 (the fit still uses the 27-hole model's geometry).
MOUNT_HOLE = 14
#: Height of the dimple points above the floor, metres (chosen: a table top, 1.0 m; the paper's
#: coupon stood on a tripod on the lab's floor at a similar working height).
TABLE_HEIGHT_M = 1.0
#: The paper's figure: the mean tip error at the coupon (§6.1.3), mm.
PAPER_MEAN_ERROR_MM = 0.5
#: Rate of the generated path, Hz (the rate of the paper's simulation paths, §6.2.2).
RATE_HZ = 1000.0
#: Standard deviation per axis of the tip's play in its dimple, metres (chosen: the paper's tip is
#: rounded, 0.5 mm across, §6.1.3, and seats in a conical dimple; what moves it is the hand's
#: changing pressure and the plastic's compliance — tens of micrometres).
TIP_PLAY_M = 20e-6
#: Band of the tip play, Hz (chosen: the hand's slow pressure changes).
TIP_PLAY_BAND_HZ = (0.2, 3.0)
#: Standard deviation per axis of the hand's tremor, a rotation of the probe about its seated tip,
#: radians (chosen: physiological tremor moves a hand-held tool's grip by roughly 0.1–0.3 mm;
#: 0.05° about a tip 0.18 m away moves the ball by about 0.16 mm).
TREMOR_RAD = math.radians(0.05)
#: Band of physiological tremor, Hz (8–12 Hz, the textbook band).
TREMOR_BAND_HZ = (8.0, 12.0)
#: How long the button is held down, seconds; the tip position of a press is the mean over the
#: estimates while it is down (chosen: a deliberate press lasts about 0.2 s, and the paper sampled
#: "the HiBall pose estimates only when we pressed the probe button", §6.1.3 — several estimates
#: per press at 2,000 a second; 0 takes the single estimate at the press).
PRESS_HOLD_S = 0.2


# --- geometry ----------------------------------------------------------------------------------


def coupon_holes(rows: int = COUPON_ROWS, columns: int = COUPON_COLUMNS, pitch_m: float = COUPON_PITCH_M) -> np.ndarray:
    """The ideal hole points in the coupon frame (module doc), ``(rows * columns, 3)`` metres,
    hole ``k`` (1-based) at row ``k-1``; the grid is centred on its middle hole (the mount)."""
    if rows < 1 or columns < 1 or not (math.isfinite(pitch_m) and pitch_m > 0):
        raise ValueError(f"coupon: rows and columns must be >= 1 and the pitch > 0 m (got {rows}, {columns}, {pitch_m})")
    r, c = np.divmod(np.arange(rows * columns), columns)
    return np.stack([(c - (columns - 1) / 2) * pitch_m, ((rows - 1) / 2 - r) * pitch_m, np.zeros(rows * columns)], axis=1)


def _rotation_matrices(quat_xyzw: np.ndarray) -> np.ndarray:
    from .quat import quat_to_matrix

    q = np.asarray(quat_xyzw, float)
    return quat_to_matrix(q / np.linalg.norm(q, axis=-1, keepdims=True))


def tip_in_world(position_m: np.ndarray, quat_xyzw: np.ndarray, tip_in_ball_m: np.ndarray = TIP_IN_BALL_M) -> np.ndarray:
    """The tip ``world_from_ball * tip_in_ball`` for poses ``(N, 3)``, ``(N, 4)`` xyzw, metres."""
    result: np.ndarray = np.asarray(position_m, float) + metrics.quat_rotate(np.asarray(quat_xyzw, float), np.broadcast_to(np.asarray(tip_in_ball_m, float), np.shape(position_m)))
    return result


# --- pivot calibration --------------------------------------------------------------------------


def pivot_calibrate(position_m: np.ndarray, quat_xyzw: np.ndarray, min_rotation_rad: float = math.radians(5.0)) -> dict[str, Any]:
    """Pivot calibration (§6.1.3) by linear least squares: the tip offset ``t`` (ball frame) and
    the pivot point ``d`` (world) that best satisfy ``R_k t + p_k = d`` over poses ``(N, 3)`` /
    ``(N, 4)`` xyzw, i.e. ``[R_k  -I] [t; d] = -p_k`` stacked.

    Returns ``tip_in_ball_m`` (3,), ``pivot_in_world_m`` (3,), ``residuals_m`` (N,) (``|R_k t + p_k
    - d|``), ``residual_rms_m``, ``poses`` and ``condition`` (of the stacked matrix). Raises
    :class:`ValueError` when the poses cannot determine the offset: fewer than 3, not finite, or
    rotating about fewer than two axes by ``min_rotation_rad`` (then a shift of the tip along that
    axis and of the pivot with it fits as well)."""
    p = np.asarray(position_m, float)
    q = np.asarray(quat_xyzw, float)
    if p.ndim != 2 or p.shape[1] != 3 or q.shape != (len(p), 4):
        raise ValueError(f"pivot calibration: positions must be (N, 3) and quaternions (N, 4), got {p.shape} and {q.shape}")
    if len(p) < 3:
        raise ValueError(f"pivot calibration needs at least 3 poses, got {len(p)}")
    if not (np.isfinite(p).all() and np.isfinite(q).all()):
        raise ValueError("pivot calibration: poses must be finite")
    r = _rotation_matrices(q)
    n = len(p)
    a = np.zeros((3 * n, 6))
    a[:, :3] = r.reshape(3 * n, 3)
    a[:, 3:] = -np.tile(np.eye(3), (n, 1))
    b = -p.reshape(3 * n)
    # Observability: the rotations relative to their mean must span two axes (their rotation
    # vectors' spread has at least two singular values of min_rotation_rad).
    rv = metrics.quat_to_rotvec(metrics.quat_mul(metrics.quat_conj(np.broadcast_to(q[0], q.shape)), q))
    spread = np.linalg.svd(rv - rv.mean(axis=0), compute_uv=False) / math.sqrt(n)
    if spread[1] * 2.0 < min_rotation_rad:
        raise ValueError(
            f"pivot calibration: the probe must be pivoted about two axes by at least {math.degrees(min_rotation_rad):g}° "
            f"(the rotations spread {', '.join(f'{math.degrees(2 * s):.2g}°' for s in spread)})"
        )
    x, *_ = np.linalg.lstsq(a, b, rcond=None)
    tip, pivot = x[:3], x[3:]
    res = np.linalg.norm(np.einsum("nij,j->ni", r, tip) + p - pivot, axis=1)
    return {
        "tip_in_ball_m": tip,
        "pivot_in_world_m": pivot,
        "residuals_m": res,
        "residual_rms_m": float(np.sqrt(np.mean(res * res))),
        "poses": int(n),
        "condition": float(np.linalg.cond(a)),
    }


# --- the coupon fit ------------------------------------------------------------------------------


def fit_coupon(measured_m: np.ndarray, ideal_m: np.ndarray) -> dict[str, Any]:
    """The least-squares 6-D (rigid) fit of the ideal holes ``(N, 3)`` (coupon frame) to the
    measured tip positions ``(N, 3)`` (world), as the paper did (§6.1.3): the rotation ``R`` and
    translation ``t`` minimising ``sum |R ideal_k + t - measured_k|^2`` (Kabsch,
    :func:`hiball.metrics.rigid_fit`); the tip errors are the distances left. Returns
    ``errors_m`` (N,), ``mean_error_m``, ``max_error_m``, ``rms_error_m``, ``R``, ``t``."""
    m = np.asarray(measured_m, float)
    i = np.asarray(ideal_m, float)
    if m.shape != i.shape or m.ndim != 2 or m.shape[1] != 3:
        raise ValueError(f"coupon fit: measured and ideal holes must both be (N, 3), got {m.shape} and {i.shape}")
    if len(m) < 3 or not np.isfinite(m).all():
        raise ValueError(f"coupon fit needs at least 3 finite tip positions, got {len(m)}")
    fit = metrics.rigid_fit(i, m)
    err = np.linalg.norm(i @ fit["R"].T + fit["t"] - m, axis=1)
    return {
        "errors_m": err,
        "mean_error_m": float(err.mean()),
        "max_error_m": float(err.max()),
        "rms_error_m": float(np.sqrt(np.mean(err * err))),
        "R": fit["R"],
        "t": fit["t"],
    }


# --- motion --------------------------------------------------------------------------------------


def _min_jerk(s: np.ndarray) -> np.ndarray:
    """The minimum-jerk profile from 0 to 1 over ``s`` in [0, 1] (zero velocity and acceleration
    at both ends; Flash & Hogan 1985, the shape of a human reach)."""
    s = np.clip(s, 0.0, 1.0)
    result: np.ndarray = s**3 * (10.0 - 15.0 * s + 6.0 * s * s)
    return result


def _band_noise(n: int, dims: int, band_hz: tuple[float, float], std: float, rng: np.random.Generator, rate_hz: float = RATE_HZ) -> np.ndarray:
    """Band-limited Gaussian noise ``(n, dims)`` with standard deviation ``std`` per axis
    (zero-phase 2nd-order Butterworth band-pass of white noise, rescaled)."""
    from scipy.signal import butter, sosfiltfilt

    if std == 0.0 or n == 0:
        return np.zeros((n, dims))
    pad = int(3 * rate_hz / band_hz[0])  # settle the filter beyond the record's ends
    x = rng.standard_normal((n + 2 * pad, dims))
    sos = butter(2, [band_hz[0], band_hz[1]], btype="bandpass", fs=rate_hz, output="sos")
    y = sosfiltfilt(sos, x, axis=0)[pad : pad + n]
    return y * (std / max(float(np.std(y)), 1e-300))


def probe_quaternions(azimuth_rad: np.ndarray, tilt_rad: np.ndarray, spin_rad: np.ndarray, tip_in_ball_m: np.ndarray = TIP_IN_BALL_M) -> np.ndarray:
    """Ball orientations (xyzw) of a probe whose axis (tip → ball) leans ``tilt_rad`` from the
    vertical towards ``azimuth_rad`` (from world +x), spun ``spin_rad`` about its own axis:
    ``R = Rz(azimuth) Ry(tilt) Rz(spin) A``, where ``A`` turns the ball frame's probe axis
    (``-tip_in_ball``) onto +z (the identity for the default tip along −z)."""
    from scipy.spatial.transform import Rotation

    axis = -np.asarray(tip_in_ball_m, float)
    norm = float(np.linalg.norm(axis))
    if not (math.isfinite(norm) and norm > 0):
        raise ValueError(f"tip offset must be a finite non-zero vector, got {tip_in_ball_m}")
    align, _ = Rotation.align_vectors([[0.0, 0.0, 1.0]], [axis / norm])
    angles = np.stack(np.broadcast_arrays(np.asarray(azimuth_rad, float), np.asarray(tilt_rad, float), np.asarray(spin_rad, float)), axis=-1)
    return (Rotation.from_euler("ZYZ", angles.reshape(-1, 3)) * align).as_quat().reshape(angles.shape[:-1] + (4,))


def _poses(tip_m: np.ndarray, angles: np.ndarray, tip_in_ball_m: np.ndarray, rng: np.random.Generator, tremor_rad: float, tip_play_m: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ball poses putting the tip at ``tip_m`` (N, 3) plus play, the probe at ``angles`` (N, 3)
    (azimuth, tilt, spin) turned by the tremor about the tip. Returns ``(position, quat, tip)``."""
    n = len(tip_m)
    q = probe_quaternions(angles[:, 0], angles[:, 1], angles[:, 2], tip_in_ball_m)
    tremor = metrics.rotvec_to_quat(_band_noise(n, 3, TREMOR_BAND_HZ, tremor_rad, rng))
    q = metrics.quat_mul(tremor, q)  # a world-frame rotation about the tip
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    tip = tip_m + _band_noise(n, 3, TIP_PLAY_BAND_HZ, tip_play_m, rng)
    pos = tip - metrics.quat_rotate(q, np.broadcast_to(np.asarray(tip_in_ball_m, float), (n, 3)))
    return pos, q, tip


def pivot_motion(
    pivot_m: np.ndarray,
    duration_s: float = 6.0,
    seed: int = 1,
    tip_in_ball_m: np.ndarray = TIP_IN_BALL_M,
    azimuth0_rad: float = 0.0,
    tilt0_rad: float = math.radians(22.0),
    tremor_rad: float = TREMOR_RAD,
    tip_play_m: float = TIP_PLAY_M,
    rate_hz: float = RATE_HZ,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The pivoting of a calibration (§6.1.3): the tip held at ``pivot_m`` while the probe sweeps
    once round a cone (azimuth from ``azimuth0_rad`` through a full turn, minimum-jerk), its tilt
    swinging ±12° about ``tilt0_rad`` and its spin ±20°, with tremor and tip play. Returns
    ``(t_s, position_m, quat_xyzw, tip_m)`` at ``rate_hz``, ``world_from_ball * tip_in_ball =
    tip_m``."""
    angles = _pivot_angles(np.arange(0.0, duration_s, 1.0 / rate_hz), duration_s, azimuth0_rad, tilt0_rad, 0.0)
    tips = np.broadcast_to(np.asarray(pivot_m, float), (len(angles), 3))
    pos, q, tip = _poses(tips, angles, np.asarray(tip_in_ball_m, float), np.random.default_rng(seed), tremor_rad, tip_play_m)
    return np.arange(len(angles)) / rate_hz, pos, q, tip


def _pivot_angles(t: np.ndarray, duration_s: float, azimuth0: float, tilt0: float, spin0: float) -> np.ndarray:
    s = t / duration_s
    env = np.sin(np.pi * s) ** 2  # zero rate at both ends: the sweep starts and stops smoothly
    az = azimuth0 + 2.0 * np.pi * _min_jerk(s)
    tilt = tilt0 + math.radians(12.0) * env * np.sin(2.0 * np.pi * 2.0 * s)
    spin = spin0 + math.radians(20.0) * env * np.sin(2.0 * np.pi * 1.5 * s)
    return np.stack([az, tilt, spin], axis=1)


@dataclass
class Session:
    """A generated coupon session (:func:`coupon_session`): the ball's true path and when and
    where the tip was."""

    #: The path, world_from_ball, at :data:`RATE_HZ`: times (N,) s, positions (N, 3) m, xyzw (N, 4).
    t_s: np.ndarray
    position_m: np.ndarray
    quat_xyzw: np.ndarray
    #: The true tip (N, 3), world metres.
    tip_m: np.ndarray
    #: The pivot calibration's window ``(start_s, end_s)`` and its dimple (1-based).
    pivot_window_s: tuple[float, float]
    pivot_hole: int
    #: Button presses: times (H,) s and the dimple (1-based) each was in.
    press_s: np.ndarray
    press_hole: np.ndarray
    #: Dwell windows ``(H, 2)`` s: the tip seated in ``press_hole``.
    dwell_s: np.ndarray
    #: The ideal holes in the coupon frame (27, 3) and the coupon's pose in the world.
    holes_in_coupon_m: np.ndarray
    world_from_coupon_R: np.ndarray
    world_from_coupon_t: np.ndarray
    tip_in_ball_m: np.ndarray
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def holes_in_world_m(self) -> np.ndarray:
        """The ideal holes in the world (27, 3), metres."""
        result: np.ndarray = self.holes_in_coupon_m @ self.world_from_coupon_R.T + self.world_from_coupon_t
        return result

    def trajectory(self) -> Any:
        """The path as a :class:`hiball.motion.Trajectory` (what :class:`hiball.lab.Lab` takes)."""
        from .motion import Trajectory

        return Trajectory(self.t_s, self.position_m, self.quat_xyzw)


def _visit_order(rows: int, columns: int, mount: int | None) -> list[int]:
    """Holes (1-based) row by row, alternating direction (the way a hand works along a plate)."""
    order = []
    for r in range(rows):
        cols = range(columns) if r % 2 == 0 else range(columns - 1, -1, -1)
        order += [r * columns + c + 1 for c in cols]
    return [h for h in order if h != mount]


def coupon_session(
    centre_xy: tuple[float, float],
    seed: int = 1,
    table_height_m: float = TABLE_HEIGHT_M,
    coupon_yaw_rad: float = 0.0,
    tip_in_ball_m: np.ndarray = TIP_IN_BALL_M,
    pivot_hole: int = 1,
    settle_s: float = 2.0,
    pivot_s: float = 6.0,
    dwell_s: float = 1.2,
    move_s: float = 0.7,
    lift_m: float = 0.015,
    tremor_rad: float = TREMOR_RAD,
    tip_play_m: float = TIP_PLAY_M,
    rate_hz: float = RATE_HZ,
) -> Session:
    """One session of the accuracy experiment (§6.1.3) as a 1 kHz path.

    The coupon lies flat on a table, its mount hole at ``centre_xy`` and ``table_height_m``, its
    rows turned ``coupon_yaw_rad`` from world +x; the person stands on its −y side, so the probe
    leans towards them. The session: ``settle_s`` held still in ``pivot_hole`` (the tracker
    converges), ``pivot_s`` pivoting about it (:func:`pivot_motion`'s sweep), then every dimple
    but the mount in turn (row by row, alternating): lifted ``lift_m``, carried and lowered in
    ``move_s`` (minimum-jerk), held ``dwell_s`` at a natural tilt (15–30° from vertical, lean
    direction ±10°, spin ±15°, drawn per dimple) with the button pressed 60 % of the way into the
    dwell, once the hand has settled. Tremor and tip play throughout (module constants).
    """
    rng = np.random.default_rng(seed)
    tip_in_ball = np.asarray(tip_in_ball_m, float)
    holes = coupon_holes()
    n_holes = len(holes)
    if not 1 <= pivot_hole <= n_holes or pivot_hole == MOUNT_HOLE:
        raise ValueError(f"pivot hole must be a dimple, 1..{n_holes} but not the mount {MOUNT_HOLE}; got {pivot_hole}")
    c, s = math.cos(coupon_yaw_rad), math.sin(coupon_yaw_rad)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    trans = np.array([centre_xy[0], centre_xy[1], table_height_m], float)
    world_holes = holes @ rot.T + trans
    lean = coupon_yaw_rad - math.pi / 2  # towards the person on the coupon's -y side
    dt = 1.0 / rate_hz

    def samples(duration: float) -> np.ndarray:
        return np.arange(int(round(duration * rate_hz))) * dt

    tips: list[np.ndarray] = []
    angs: list[np.ndarray] = []
    t_now = 0.0
    start_angles = np.array([lean, math.radians(22.0), 0.0])
    # 1. Held still in the pivot dimple while the tracker converges.
    ts = samples(settle_s)
    tips.append(np.broadcast_to(world_holes[pivot_hole - 1], (len(ts), 3)))
    angs.append(np.broadcast_to(start_angles, (len(ts), 3)))
    t_now += len(ts) * dt
    # 2. The pivot.
    ts = samples(pivot_s)
    pivot_window = (t_now, t_now + len(ts) * dt)
    tips.append(np.broadcast_to(world_holes[pivot_hole - 1], (len(ts), 3)))
    angs.append(_pivot_angles(ts, pivot_s, *start_angles))
    t_now += len(ts) * dt
    here, here_ang = world_holes[pivot_hole - 1], angs[-1][-1].copy()
    here_ang[0] = start_angles[0]  # the sweep went once round: the same lean, unwound
    # 3. Dimple by dimple.
    press, press_hole, dwell = [], [], []
    for hole in _visit_order(COUPON_ROWS, COUPON_COLUMNS, MOUNT_HOLE):
        target = world_holes[hole - 1]
        target_ang = np.array([lean + rng.normal(0.0, math.radians(10.0)), rng.uniform(math.radians(15.0), math.radians(30.0)), rng.normal(0.0, math.radians(15.0))])
        ts = samples(move_s)
        f = _min_jerk(ts / move_s)[:, None]
        tip = here + f * (target - here)
        tip[:, 2] += lift_m * np.sin(np.pi * f[:, 0])
        tips.append(tip)
        angs.append(here_ang + f * (target_ang - here_ang))
        t_now += len(ts) * dt
        ts = samples(dwell_s)
        tips.append(np.broadcast_to(target, (len(ts), 3)))
        angs.append(np.broadcast_to(target_ang, (len(ts), 3)))
        dwell.append((t_now, t_now + len(ts) * dt))
        press.append(t_now + 0.6 * dwell_s)
        press_hole.append(hole)
        t_now += len(ts) * dt
        here, here_ang = target, target_ang
    # 4. A last moment still, so the last press is not at the end of the record.
    ts = samples(0.5)
    tips.append(np.broadcast_to(here, (len(ts), 3)))
    angs.append(np.broadcast_to(here_ang, (len(ts), 3)))
    tip_nominal = np.concatenate(tips)
    angles = np.concatenate(angs)
    pos, q, tip = _poses(tip_nominal, angles, tip_in_ball, rng, tremor_rad, tip_play_m)
    t = np.arange(len(pos)) * dt
    return Session(
        t_s=t, position_m=pos, quat_xyzw=q, tip_m=tip, pivot_window_s=pivot_window, pivot_hole=int(pivot_hole),
        press_s=np.array(press), press_hole=np.array(press_hole, dtype=int), dwell_s=np.array(dwell),
        holes_in_coupon_m=holes, world_from_coupon_R=rot, world_from_coupon_t=trans, tip_in_ball_m=tip_in_ball,
        info={"centre_xy": [float(centre_xy[0]), float(centre_xy[1])], "table_height_m": float(table_height_m), "coupon_yaw_rad": float(coupon_yaw_rad),
              "duration_s": float(t[-1]), "settle_s": settle_s, "pivot_s": pivot_s, "dwell_s": dwell_s, "move_s": move_s, "lift_m": lift_m,
              "tremor_deg": math.degrees(tremor_rad), "tip_play_mm": tip_play_m * 1e3, "seed": int(seed)},
    )


# --- scoring a tracked session -------------------------------------------------------------------


def sample_presses(t_s: np.ndarray, press_s: np.ndarray, hold_s: float = PRESS_HOLD_S) -> list[np.ndarray]:
    """For each button press, the indices of the estimates read while the button is down: those
    in ``[press, press + hold_s)``, or, for ``hold_s == 0`` (or a hold that catches none), the
    first estimate at or after the press."""
    t = np.asarray(t_s, float)
    out = []
    for p in np.asarray(press_s, float):
        a = int(np.searchsorted(t, p, side="left"))
        b = int(np.searchsorted(t, p + max(hold_s, 0.0), side="left"))
        if a >= len(t):
            raise ValueError(f"a button press at {p:g} s came after the last estimate ({t[-1] if len(t) else float('nan'):g} s)")
        out.append(np.arange(a, max(b, a + 1)))
    return out


def _score(session: Session, t: np.ndarray, p: np.ndarray, q: np.ndarray, tip_in_ball: np.ndarray, hold_s: float) -> dict[str, Any]:
    """Tip positions at the presses (each the mean over its estimates) and the coupon fit."""
    measured = np.array([tip_in_world(p[i], q[i], tip_in_ball).mean(axis=0) for i in sample_presses(t, session.press_s, hold_s)])
    ideal = session.holes_in_coupon_m[session.press_hole - 1]
    return fit_coupon(measured, ideal) | {"measured_m": measured}


#: Where the tracker's LED map starts (``run_coupon(led_map=...)``): ``learned`` — the database a
#: warm-up walk over the room learned (the paper's system was in daily use, its LED positions long
#: refined by autocalibration, §5.4); ``design`` — the design positions, as after installation.
LED_MAPS = ("learned", "design")
#: Length of the warm-up walk that learns the ``learned`` map, simulated seconds (chosen: long
#: enough to pass under most of the room's LEDs at least once).
WARMUP_S = 30.0


def learn_led_map(seed: int, path: str, led_error_mm: float | None = None, duration_s: float = WARMUP_S, ceiling: Any = None, run_options: dict[str, Any] | None = None) -> dict[str, Any]:
    """Walk the built-in ``walk`` path in the lab of ``seed`` (the same true LEDs as the coupon's)
    and write the LED database it learned to ``path``. Returns the walk's LED figures."""
    from . import lab as lab_mod
    from .fileio import write_text_atomic

    the_lab, _ = lab_mod.build_lab(path="walk", duration_s=duration_s, seed=seed, ceiling=ceiling, led_error_mm=led_error_mm)
    run = lab_mod.simulate(the_lab, {"seed": int(seed)}, duration_s=min(duration_s, float(the_lab.duration_s)), seed=int(seed), **(run_options or {}))
    write_text_atomic(path, run["led_database_json"])
    s = metrics.summarize(run, the_lab, False)
    return {"duration_s": float(duration_s), "led_error_rms_mm_initial": s["led_error_rms_mm_initial"], "led_error_rms_mm_final": s["led_error_rms_mm_final"], "leds_measured": s["leds_measured"]}


def run_coupon(
    seed: int = 1,
    led_map: str = "learned",
    led_error_mm: float | None = None,
    use_autocal: bool = True,
    led_database: str | None = None,
    hold_s: float = PRESS_HOLD_S,
    tracker: dict[str, Any] | None = None,
    ceiling: Any = None,
    table_height_m: float = TABLE_HEIGHT_M,
    session: Session | None = None,
    run_options: dict[str, Any] | None = None,
    **session_options: Any,
) -> dict[str, Any]:
    """Track a coupon session (:func:`coupon_session`, placed at the middle of the room's floor)
    in the simulated lab and score it (§6.1.3). ``led_map`` is where the tracker's LED map starts
    (:data:`LED_MAPS`), unless ``led_database`` (a file an earlier run saved, ``hiball simulate
    --out``) is given; ``led_error_mm`` sets the true LEDs' installation error per axis (default:
    the lab's); ``hold_s`` how long each press lasts (:data:`PRESS_HOLD_S`); ``tracker``
    overrides the tracker configuration; ``run_options`` the run options of the warm-up and the
    session (e.g. ``{"start_from_truth": True}``, the privileged start of studies).

    Returns ``mean_error_mm``, ``max_error_mm``, ``rms_error_mm`` and ``errors_mm`` (per dimple,
    with ``holes``) of the fit with the calibrated tip offset; ``pivot`` (the calibration:
    ``tip_in_ball_mm``, ``tip_offset_error_mm`` against the truth, ``pivot_residual_rms_mm``,
    poses); the same fit ``with_true_offset`` (the pivot calibration's part), ``single_estimate``
    (one estimate per press: more tracking noise), ``dwell_average`` (every estimate of the
    dwell's second half: less) and ``with_true_poses`` (the tip play's floor); ``tracking``
    (pose errors at the presses), ``session``, ``config`` and ``wall_seconds``."""
    import os
    import tempfile

    from . import lab as lab_mod

    started = time.perf_counter()
    if led_map not in LED_MAPS:
        raise ValueError(f"led_map: {led_map!r} is not one of {', '.join(LED_MAPS)}")
    if not (math.isfinite(hold_s) and hold_s >= 0):
        raise ValueError(f"hold_s: must be a finite number >= 0, got {hold_s}")
    ceiling = ceiling if ceiling is not None else lab_mod.Ceiling.unc_default()
    if session is None:
        room = lab_mod.default_room(ceiling)
        session = coupon_session(room["centre_xy"], seed=seed, table_height_m=table_height_m, **session_options)
    overrides: dict[str, Any] = {"seed": int(seed)}
    if led_error_mm is not None:
        overrides["led_error_sigma_m"] = float(led_error_mm) * 1e-3
    the_lab = lab_mod.Lab(ceiling, [session.trajectory()], json.dumps(lab_mod.lab_config(**overrides)))
    cfg = lab_mod._merge(lab_mod.tracker_config(**(tracker or {})), {"filter": {"use_autocal": bool(use_autocal)}, "seed": int(seed)}, "tracker config")
    duration = float(the_lab.duration_s)
    warmup = None
    with tempfile.TemporaryDirectory() as tmp:
        db = led_database
        if db is None and led_map == "learned":
            db = os.path.join(tmp, "leds.json")
            warmup = learn_led_map(seed, db, led_error_mm, ceiling=ceiling, run_options=run_options)
        run = lab_mod.simulate(the_lab, cfg, led_database=db, duration_s=duration, seed=int(seed), **(run_options or {}))
    t = np.asarray(run["t_s"], float)
    p, q = np.asarray(run["position_m"], float), np.asarray(run["quat_xyzw"], float)
    pt, qt = np.asarray(run["true_position_m"], float), np.asarray(run["true_quat_xyzw"], float)
    a, b = session.pivot_window_s
    win = (t >= a) & (t < b)
    cal = pivot_calibrate(p[win], q[win])
    tip_true = session.tip_in_ball_m
    main = _score(session, t, p, q, cal["tip_in_ball_m"], hold_s)
    true_off = _score(session, t, p, q, tip_true, hold_s)
    single = _score(session, t, p, q, cal["tip_in_ball_m"], 0.0)
    half_dwell = float(session.dwell_s[0, 1] - session.dwell_s[0, 0]) / 2
    dwell = Session(**{**session.__dict__, "press_s": session.dwell_s[:, 1] - half_dwell})
    averaged = _score(dwell, t, p, q, cal["tip_in_ball_m"], half_dwell)
    truth = _score(session, t, pt, qt, tip_true, hold_s)
    first = np.array([i[0] for i in sample_presses(t, session.press_s, hold_s)])
    pos_err = metrics.position_error_m(p[first], pt[first])
    ori_err = metrics.orientation_error_rad(q[first], qt[first])
    # The tip's error straight against the truth (before the rigid fit takes out what is common).
    tip_abs = np.linalg.norm(main["measured_m"] - session.holes_in_world_m[session.press_hole - 1], axis=1)

    def mm(v: float | np.floating[Any]) -> float:
        return float(v) * 1e3

    def pair(r: dict[str, Any]) -> dict[str, float]:
        return {"mean_error_mm": mm(r["mean_error_m"]), "max_error_mm": mm(r["max_error_m"])}

    lab_cfg = json.loads(the_lab.config_json())
    return {
        "mean_error_mm": mm(main["mean_error_m"]),
        "max_error_mm": mm(main["max_error_m"]),
        "rms_error_mm": mm(main["rms_error_m"]),
        "paper_mean_error_mm": PAPER_MEAN_ERROR_MM,
        "holes": session.press_hole.tolist(),
        "errors_mm": (main["errors_m"] * 1e3).tolist(),
        "pivot": {
            "hole": session.pivot_hole,
            "poses": cal["poses"],
            "duration_s": float(b - a),
            "tip_in_ball_mm": (cal["tip_in_ball_m"] * 1e3).tolist(),
            "tip_in_ball_true_mm": (tip_true * 1e3).tolist(),
            "tip_offset_error_mm": mm(np.linalg.norm(cal["tip_in_ball_m"] - tip_true)),
            "pivot_residual_rms_mm": mm(cal["residual_rms_m"]),
            "pivot_error_mm": mm(np.linalg.norm(cal["pivot_in_world_m"] - session.holes_in_world_m[session.pivot_hole - 1])),
            "condition": cal["condition"],
        },
        "with_true_offset": pair(true_off),
        "single_estimate": pair(single),
        "dwell_average": pair(averaged),
        "with_true_poses": pair(truth),
        "tip_error_before_fit_mean_mm": mm(tip_abs.mean()),
        "tracking": {
            "position_error_at_presses_mean_mm": mm(pos_err.mean()),
            "orientation_error_at_presses_mean_deg": math.degrees(float(ori_err.mean())),
            "estimates_per_press_mean": float(np.mean([len(i) for i in sample_presses(t, session.press_s, hold_s)])),
            "estimates_per_second": float((np.asarray(run["kind"]) == 0).sum() / duration),
            "lost_lock": int(run["stats"]["lost_lock"]),
            "rejected": int(run["stats"]["rejected"]),
        },
        "session": dict(session.info, presses=int(len(session.press_s)), pivot_hole=session.pivot_hole),
        "config": {
            "seed": int(seed), "led_error_mm": float(lab_cfg["led_error_sigma_m"]) * 1e3, "use_autocal": bool(use_autocal),
            "led_map": "file" if led_database is not None else led_map, "led_database": led_database, "warmup": warmup, "hold_s": float(hold_s),
        },
        "wall_seconds": time.perf_counter() - started,
    }


def contributions(seed: int = 1, base: dict[str, Any] | None = None, progress: bool = False, **options: Any) -> dict[str, Any]:
    """What limits the coupon result. Beside the default session (``base``, run if not given)
    and its splits (true tip offset: the pivot calibration's part; one estimate per press, or the
    dwell's average: the tracking noise's part; true poses: the tip play's floor), two more runs of
    the same session: LEDs at their design positions (autocalibration not yet done) and a perfect
    LED map (no installation error, autocalibration off so that it stays perfect). Returns ``{"runs": {name: result}, "summary": [rows]}``,
    rows ``case``, ``mean_error_mm``, ``max_error_mm``, ``note``."""
    from tqdm import tqdm

    opts = dict(options)
    opts.pop("led_map", None)
    runs: dict[str, Any] = {}
    with tqdm(total=3, desc="hiball coupon", unit="run", disable=not progress) as bar:
        runs["default"] = base if base is not None else run_coupon(seed=seed, **opts)
        bar.update()
        runs["design LED map"] = run_coupon(seed=seed, **dict(opts, led_map="design"))
        bar.update()
        runs["perfect LED map"] = run_coupon(seed=seed, **dict(opts, led_error_mm=0.0, led_map="design", use_autocal=False))
        bar.update()
    d = runs["default"]
    hold = d["config"]["hold_s"]
    rows = [
        ("default", d, f"LED map as learned by a {WARMUP_S:g} s walk, calibrated tip offset, estimates averaged over each {hold:g} s press"),
        ("  with the true tip offset", d["with_true_offset"], "removes the pivot calibration's error"),
        ("  one estimate per press", d["single_estimate"], "more tracking noise"),
        ("  averaging each dwell's second half", d["dwell_average"], "less tracking noise"),
        ("  with the true poses", d["with_true_poses"], "no tracking error: the tip play's floor"),
        ("LEDs at their design positions", runs["design LED map"], f"autocalibration only during the session ({runs['design LED map']['config']['led_error_mm']:g} mm installation error per axis)"),
        ("perfect LED map, autocalibration off", runs["perfect LED map"], "LEDs exactly at their design positions and kept there: tracking noise, pivot calibration and tip play only"),
    ]
    summary = [{"case": name.strip(), "mean_error_mm": r["mean_error_mm"], "max_error_mm": r["max_error_mm"], "note": note} for name, r, note in rows]
    return {"runs": runs, "summary": summary}
