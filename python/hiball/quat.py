"""Hamilton quaternions ``(x, y, z, w)`` (w last, as in files), vectorised over leading axes:
the one place the package's Python does quaternion maths (the crate's conventions, stated in
``crates/hiball-core/src/lib.rs``)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = [
    "quat_conj",
    "quat_from_ypr_deg",
    "quat_mul",
    "quat_rotate",
    "quat_to_matrix",
    "quat_to_rotvec",
    "rotvec_to_quat",
]


def quat_conj(q: np.ndarray) -> np.ndarray:
    """Conjugate (= inverse for unit quaternions) of ``(..., 4)`` xyzw quaternions."""
    q = np.asarray(q, dtype=float)
    return np.concatenate([-q[..., :3], q[..., 3:]], axis=-1)


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a b`` of ``(..., 4)`` xyzw quaternions."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    av, aw = a[..., :3], a[..., 3:]
    bv, bw = b[..., :3], b[..., 3:]
    v = aw * bv + bw * av + np.cross(av, bv)
    w = aw * bw - np.sum(av * bv, axis=-1, keepdims=True)
    return np.concatenate([v, w], axis=-1)


def quat_rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors ``v`` (..., 3) by unit quaternions ``q`` (..., 4): ``q v q^-1``."""
    q = np.asarray(q, dtype=float)
    v = np.asarray(v, dtype=float)
    u, w = q[..., :3], q[..., 3:]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def quat_to_rotvec(q: np.ndarray) -> np.ndarray:
    """Rotation vectors (axis times angle in ``[0, pi]``, radians) of unit quaternions."""
    q = np.asarray(q, dtype=float)
    q = np.where(q[..., 3:] < 0.0, -q, q)  # the shorter way round
    v = q[..., :3]
    s = np.linalg.norm(v, axis=-1, keepdims=True)
    angle = 2.0 * np.arctan2(s, q[..., 3:])
    # angle / s -> 2 as s -> 0 (series 2 + s^2/3 ... is not needed at double precision for s > 1e-8)
    scale = np.where(s > 1e-12, angle / np.where(s > 1e-12, s, 1.0), 2.0)
    return v * scale


def rotvec_to_quat(r: np.ndarray) -> np.ndarray:
    """Unit quaternions (xyzw) of rotation vectors ``r`` (..., 3), radians."""
    r = np.asarray(r, dtype=float)
    a = np.linalg.norm(r, axis=-1, keepdims=True)
    half = 0.5 * a
    scale = np.where(a > 1e-12, np.sin(half) / np.where(a > 1e-12, a, 1.0), 0.5)
    return np.concatenate([r * scale, np.cos(half)], axis=-1)


def quat_to_matrix(q: Any) -> np.ndarray:
    """Rotation matrices ``(..., 3, 3)`` of unit quaternions ``(..., 4)`` (a single quaternion
    gives one 3×3 matrix)."""
    q = np.asarray(q, dtype=float)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    rows = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ]
    return np.stack([np.stack(r, axis=-1) for r in rows], axis=-2)


def quat_from_ypr_deg(yaw_deg: float, pitch_deg: float, roll_deg: float) -> list[float]:
    """Hamilton quaternion ``(x, y, z, w)`` of ``Rz(yaw) · Ry(pitch) · Rx(roll)``."""
    hy, hp, hr = (math.radians(a) / 2 for a in (yaw_deg, pitch_deg, roll_deg))
    cy, sy, cp, sp, cr, sr = math.cos(hy), math.sin(hy), math.cos(hp), math.sin(hp), math.cos(hr), math.sin(hr)
    return [
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
        cr * cp * cy + sr * sp * sy,
    ]
