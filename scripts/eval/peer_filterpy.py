#!/usr/bin/env python3
"""The same 15-state SCAAT step in filterpy and in hiball, timed in one invocation.

The step is the criterion benchmark ``scaat/update_15_state_autocal``: one LEPD reading of one
LED (paper §5.3) with autocalibration (§5.4) — the time update of the 12-element pose state to
the reading, the state augmented with the LED's position (15 elements), the 2-D update with the
analytic Jacobian of eq. (3)–(4) in Joseph form, the LED extracted back and the orientation
increment folded into the external quaternion. The stream is hiball's own
(``hiball_eval::setups::UpdateStream``): 64 LEDs read round-robin, a quarter millisecond apart.

hiball's side runs in Rust (``cargo run --release -p hiball-eval --example peer_stream``), which
prints the stream, the state after its first updates, and its median time per update. filterpy's
``ExtendedKalmanFilter`` then runs the same stream: ``predict()`` with the same ``F`` and ``Q``,
``update(z, HJacobian, Hx, R)`` with the same measurement model and Jacobian in numpy, and the
same fold. Before any time is printed the script checks that filterpy's state after the first
updates is hiball's (else it stops: the comparison would be of different filters). filterpy has
no innovation gate; hiball's step includes one.

Run: ``python scripts/eval/peer_filterpy.py`` (needs ``pip install '.[bench]'`` for filterpy,
and cargo). Prints both medians and their ratio.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

try:
    from filterpy.kalman import ExtendedKalmanFilter
except ImportError:  # pragma: no cover - a clear message, not a traceback
    sys.exit("peer_filterpy: filterpy is not installed (pip install '.[bench]')")

ROOT = Path(__file__).resolve().parents[2]


def rust_stream() -> dict[str, Any]:
    out = subprocess.run(["cargo", "run", "--quiet", "--release", "-p", "hiball-eval", "--example", "peer_stream"], cwd=ROOT, check=True, capture_output=True, text=True)
    return dict(json.loads(out.stdout))


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of quaternions ``[x, y, z, w]``."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return np.array([aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz])


def quat_exp(phi: np.ndarray) -> np.ndarray:
    th = float(np.linalg.norm(phi))
    if th < 1e-12:
        return np.array([0.5 * phi[0], 0.5 * phi[1], 0.5 * phi[2], 1.0])
    s = np.sin(0.5 * th) / th
    return np.array([s * phi[0], s * phi[1], s * phi[2], np.cos(0.5 * th)])


def rot(q: np.ndarray) -> np.ndarray:
    x, y, z, w = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def skew(a: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


def right_jacobian(phi: np.ndarray) -> np.ndarray:
    th2 = float(phi @ phi)
    k = skew(phi)
    if th2 < 1e-10:
        return np.eye(3) - 0.5 * k + k @ k / 6.0
    th = np.sqrt(th2)
    return np.eye(3) - (1 - np.cos(th)) / th2 * k + (th - np.sin(th)) / (th2 * th) * k @ k


class FilterpyScaat:
    """The SCAAT step of ``hiball``'s filter written on filterpy's ExtendedKalmanFilter."""

    def __init__(self, s: dict[str, Any]) -> None:
        self.views = [np.array(v).reshape(3, 4) for v in s["view_matrices_row_major"]]
        self.q = np.array(s["initial_quat_xyzw"], float)
        self.x12 = np.zeros(12)
        self.x12[0:3] = s["initial_position_m"]
        self.p12 = np.array(s["initial_covariance"]).reshape(12, 12).T
        self.leds = [(np.array(l["position_m"], float), np.array(l["covariance_m2"]).reshape(3, 3).T) for l in s["leds"]]
        self.obs = [(int(l["view"]), np.array(l["uv_m"], float), np.array(l["var_uv_m2"], float)) for l in s["leds"]]
        self.mu_p = np.array(s["position_noise_m2_per_s3"], float)
        self.mu_o = np.array(s["orientation_noise_rad2_per_s3"], float)
        self.floor = float(s["measurement_variance_floor_m2"])
        self.dt = float(s["dt_s"])
        self.ekf = ExtendedKalmanFilter(dim_x=15, dim_z=2)
        dt = self.dt
        f = np.eye(15)
        qm = np.zeros((15, 15))
        for pose, rate, mu in ((0, 3, self.mu_p), (6, 9, self.mu_o)):
            for i in range(3):
                f[pose + i, rate + i] = dt
                qm[pose + i, pose + i] = mu[i] * dt**3 / 3
                qm[pose + i, rate + i] = qm[rate + i, pose + i] = mu[i] * dt**2 / 2
                qm[rate + i, rate + i] = mu[i] * dt
        self.ekf.F = f
        self.ekf.Q = qm
        self.next = 0

    def _jacobian(self, x: np.ndarray, view: int) -> tuple[np.ndarray, np.ndarray]:
        p, phi, led = x[0:3], x[6:9], x[12:15]
        r = rot(quat_mul(self.q, quat_exp(phi)))
        rt = r.T
        w = rt @ (led - p)
        vm = self.views[view]
        c = vm[:, :3] @ w + vm[:, 3]
        iz = 1.0 / c[2]
        uv = c[:2] * iz
        j_c = np.array([[iz, 0.0, -uv[0] * iz], [0.0, iz, -uv[1] * iz]])
        j_w = j_c @ vm[:, :3]
        j_l = j_w @ rt
        h = np.zeros((2, 15))
        h[:, 0:3] = -j_l
        h[:, 6:9] = j_w @ skew(w) @ right_jacobian(phi)
        h[:, 12:15] = j_l
        return uv, h

    def step(self) -> None:
        k = self.next
        self.next = (k + 1) % len(self.leds)
        led, led_cov = self.leds[k]
        view, uv, var = self.obs[k]
        ekf = self.ekf
        ekf.x = np.concatenate([self.x12, led])
        p = np.zeros((15, 15))
        p[:12, :12] = self.p12
        p[12:, 12:] = led_cov
        ekf.P = p
        ekf.predict()  # the pose's time update; the LED does not move (its rows of F and Q are I and 0)
        # filterpy asks for the Jacobian and then the prediction at the same prior state: both
        # come from one evaluation of the model, as in hiball's step.
        cache: dict[str, np.ndarray] = {}

        def jacobian(x: np.ndarray) -> np.ndarray:
            cache["uv"], h = self._jacobian(x, view)
            return h

        def predicted(x: np.ndarray) -> np.ndarray:
            return cache["uv"] if "uv" in cache else self._jacobian(x, view)[0]

        ekf.update(uv, jacobian, predicted, R=np.diag(var + self.floor))
        x = ekf.x
        self.q = quat_mul(self.q, quat_exp(x[6:9]))
        self.q /= np.linalg.norm(self.q)
        x[6:9] = 0.0
        self.x12 = x[:12].copy()
        self.p12 = ekf.P[:12, :12].copy()
        self.leds[k] = (x[12:15].copy(), ekf.P[12:, 12:].copy())


def check_same(s: dict[str, Any]) -> float:
    """filterpy's state after the stream's first updates against hiball's: the worst difference
    over position, velocity, orientation, the covariance diagonal and LED 0, each relative to the
    larger of the value and a floor (the readings are exact, so the velocity stays at round-off
    around zero: it is compared to 1 µm/s)."""
    f = FilterpyScaat(s)
    a = s["after"]
    for _ in range(int(a["steps"])):
        f.step()
    q = f.q if float(np.dot(f.q, a["quat_xyzw"])) >= 0 else -f.q
    pairs = [
        (f.x12[0:3], a["position_m"], 1e-9),
        (f.x12[3:6], a["velocity_m_per_s"], 1e-6),
        (q, a["quat_xyzw"], 1e-9),
        (np.diag(f.p12), a["covariance_diagonal"], 1e-300),
        (f.leds[0][0], a["led0_position_m"], 1e-9),
        (np.diag(f.leds[0][1]), a["led0_covariance_diagonal"], 1e-300),
    ]
    worst = 0.0
    for ours, theirs, floor in pairs:
        theirs = np.asarray(theirs, float)
        diff = np.abs(np.asarray(ours) - theirs) / np.maximum(np.abs(theirs), floor)
        worst = max(worst, float(diff.max()))
    return worst


def time_filterpy(s: dict[str, Any], batches: int = 15, batch: int = 300) -> float:
    f = FilterpyScaat(s)
    for _ in range(200):
        f.step()
    per = []
    for _ in range(batches):
        t0 = time.perf_counter()
        for _ in range(batch):
            f.step()
        per.append((time.perf_counter() - t0) / batch * 1e9)
    return float(np.median(per))


def main() -> int:
    s = rust_stream()
    worst = check_same(s)
    print(f"same step: filterpy's state after {s['after']['steps']} updates differs from hiball's by at most {worst:.1e} (relative)")
    if not worst < 1e-6:
        print("peer_filterpy: the two filters do not compute the same step; no timing printed", file=sys.stderr)
        return 1
    ours_first = float(s["median_ns_per_update"])
    theirs = time_filterpy(s)
    ours_again = float(rust_stream()["median_ns_per_update"])
    ours = float(np.median([ours_first, ours_again]))
    print(f"hiball (Rust) median per update: {ours:.0f} ns ({ours_first:.0f} ns before filterpy's run, {ours_again:.0f} ns after)")
    print(f"filterpy ExtendedKalmanFilter median per update: {theirs / 1e3:.1f} µs")
    print(f"ratio: hiball is {theirs / ours:.0f}x faster")
    return 0


if __name__ == "__main__":
    sys.exit(main())
