"""hiball.sensor — the measurement chain (paper §4.1, §5.2, §6.2.1).

A light spot on a duo-lateral LEPD (UDT DLS-4) → four photocurrents → transimpedance amplifiers
and 16-bit A/D converters, accumulated in three phases (dark, light, dark) with shot, Johnson and
amplifier noise, offset drift, quantisation and clipping → the host's dark-light-dark
subtraction, centroid and predicted variance → automatic gain control of the next flash.

Everything runs in the Rust core; these functions take and return numpy arrays per batch.

Example::

    import numpy as np
    from hiball import sensor
    p = sensor.SensorParams()
    raw = sensor.simulate_readings(p, np.zeros((1000, 2)), np.full(1000, 2e-7),
                                   integrations=4, seed=1)
    strength, uv, var, outcome = sensor.interpret(raw, p)
    assert (outcome == sensor.OUTCOME_SEEN).all()
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from ._hiball import (
    SENSOR_CHANNELS as CHANNELS,
    SENSOR_OUTCOME_NOT_SEEN as OUTCOME_NOT_SEEN,
    SENSOR_OUTCOME_SATURATED as OUTCOME_SATURATED,
    SENSOR_OUTCOME_SEEN as OUTCOME_SEEN,
    Agc,
    SensorParams,
)
from ._hiball import sensor_cycle_duration_s as _cycle_duration_s
from ._hiball import sensor_interpret as _interpret
from ._hiball import sensor_led_on_time_s as _led_on_time_s
from ._hiball import sensor_noise_budget as _noise_budget
from ._hiball import sensor_simulate_readings as _simulate_readings
from .types import F64Array, I8Array, I64Array, NoiseBudget, RawReadings

__all__ = [
    "CHANNELS",
    "OUTCOME_SEEN",
    "OUTCOME_NOT_SEEN",
    "OUTCOME_SATURATED",
    "Agc",
    "SensorParams",
    "default_params",
    "simulate_readings",
    "interpret",
    "noise_budget",
    "cycle_duration_s",
    "led_on_time_s",
]


def default_params() -> dict[str, float]:
    """The default sensor parameters as a ``{name: value}`` dict (units in the names)."""
    return SensorParams().to_dict()


def simulate_readings(
    params: SensorParams | None,
    uv: Any,
    current_a: Any,
    background_a: float | None = None,
    led_current_a: float | None = None,
    integrations: int = 4,
    seed: int = 0,
) -> RawReadings:
    """Simulate one dark-light-dark reading per row.

    ``uv``: (N, 2) spot centroids on the LEPD, metres from the centre of the active area.
    ``current_a``: (N,) photocurrent of each spot while the LED is on, amperes.
    ``background_a``: constant background photocurrent over the LEPD (default: the parameters'
    ``typical_background_a``). ``led_current_a``/``integrations``: the LED drive (default current:
    the parameters' ``led_max_current_a``, full drive). One RNG seeded
    with ``seed`` serves the whole batch, so a seed gives identical arrays.

    Returns ``{"dark_before", "light", "dark_after"}`` (N, 4) int64 accumulated counts per
    channel (x+, x−, y+, y−) and ``"integrations"`` (N,) uint32.
    """
    p = params if params is not None else SensorParams()
    if background_a is None:
        background_a = float(p.get("typical_background_a"))
    if led_current_a is None:
        led_current_a = float(p.get("led_max_current_a"))
    uv_arr = np.ascontiguousarray(np.asarray(uv, dtype=np.float64).reshape(-1, 2))
    cur = np.ascontiguousarray(np.asarray(current_a, dtype=np.float64).reshape(-1))
    return _simulate_readings(
        p, uv_arr, cur, float(background_a), float(led_current_a), int(integrations), int(seed)
    )


def interpret(
    raw: RawReadings, params: SensorParams | None = None
) -> tuple[F64Array, F64Array, F64Array, I8Array]:
    """The host's chain over a batch of raw readings (as from :func:`simulate_readings`).

    Returns ``(strength, uv, var_uv, outcome)``: strength (N,) net counts per integration over
    the four channels; uv (N, 2) metres and var_uv (N, 2) m², NaN unless seen; outcome (N,) int8,
    :data:`OUTCOME_SEEN`, :data:`OUTCOME_NOT_SEEN` or :data:`OUTCOME_SATURATED`.
    """

    def counts(a: ArrayLike) -> I64Array:
        return np.ascontiguousarray(np.asarray(a, dtype=np.int64).reshape(-1, CHANNELS))

    ints = np.ascontiguousarray(np.asarray(raw["integrations"], dtype=np.uint32).reshape(-1))
    return _interpret(params, counts(raw["dark_before"]), counts(raw["light"]), counts(raw["dark_after"]), ints)


def noise_budget(
    params: SensorParams | None,
    uv: tuple[float, float],
    current_a: float,
    background_a: float | None = None,
    integrations: int = 4,
) -> NoiseBudget:
    """Predicted variance of u and v split by noise source for one spot (m² per part)."""
    p = params if params is not None else SensorParams()
    if background_a is None:
        background_a = float(p.get("typical_background_a"))
    u, v = uv
    return _noise_budget(p, [float(u), float(v)], float(current_a), float(background_a), int(integrations))


def cycle_duration_s(params: SensorParams | None, integrations: int, current_a: float | None = None) -> float:
    """Wall time of one dark-light-dark cycle, seconds (default current: full drive)."""
    return _cycle_duration_s(params, int(integrations), None if current_a is None else float(current_a))


def led_on_time_s(params: SensorParams | None, integrations: int, current_a: float | None = None) -> float:
    """Time the LED is on during one cycle, seconds (≤ 200 µs for every AGC drive; default
    current: full drive)."""
    return _led_on_time_s(params, int(integrations), None if current_a is None else float(current_a))
