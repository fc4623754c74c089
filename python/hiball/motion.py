"""Motion paths (paper §6.2.2): TUM files, the paper's 2 Hz zero-phase low-pass and 1 kHz
resampling, capture drop-outs, placing a recorded path in the lab, built-in generated paths and
their statistics.

Poses are ``world_from_body``: positions in metres, unit Hamilton quaternions written
``x y z w`` (w last). After :func:`place_in_lab`, and for :func:`generated_path`, the body is the
ball (z up through the top lens).

Example::

    from hiball import motion
    path = motion.generated_path("walk", 10.0, seed=1, centre_xy=(3, 4),
                                 floor_min_xy=(0.5, 0.5), floor_max_xy=(5.5, 7.5),
                                 ceiling_height_m=2.9)
    pos, quat = path.pose_at([0.0, 0.5, 1.0])
    print(motion.motion_stats(path)["speed_rms_m_s"])
"""

from __future__ import annotations

from typing import Any

from ._hiball import (
    GENERATED_PATH_NAMES,
    STANDING_HEAD_HEIGHT_M,
    Trajectory,
    detect_gaps,
    filtfilt,
    format_tum,
    GeneratedPath,
    generated_path,
    handle_gaps,
    motion_stats,
    parse_tum,
    place_in_lab,
    preprocess,
    preprocess_with_report,
    read_tum,
    write_tum,
)

__all__ = [
    "GENERATED_PATH_NAMES",
    "STANDING_HEAD_HEIGHT_M",
    "Trajectory",
    "detect_gaps",
    "filtfilt",
    "format_tum",
    "GeneratedPath",
    "generated_path",
    "handle_gaps",
    "load_recorded_path",
    "motion_stats",
    "parse_tum",
    "place_in_lab",
    "preprocess",
    "preprocess_with_report",
    "read_tum",
    "write_tum",
]


def load_recorded_path(
    path: str,
    *,
    centre_xy: tuple[float, float],
    up_axis: str = "+z",
    head_height_m: float | None = None,
    ceiling_height_m: float | None = None,
    cutoff_hz: float | None = None,
    rate_hz: float | None = None,
    max_bridge_s: float | None = None,
) -> tuple[Trajectory, dict[str, Any]]:
    """Read a recorded TUM path and make it a simulator path, as the paper did (§6.2.2).

    Reads the file, handles capture drop-outs (bridges those up to ``max_bridge_s``, keeps the
    longest segment between longer ones), resamples at ``rate_hz`` and low-passes at
    ``cutoff_hz`` (zero phase; these three default to the Rust ``PreprocessOptions``, §6.2.2's
    2 Hz and 1 kHz, bridging up to 0.25 s), then places it under the ceiling (``up_axis`` to +z, centred at
    ``centre_xy``, ball mounted top lens up on average, optional mean head height and ceiling
    clearance). Filtering and placing commute: placing is a constant rotation on each side of
    the quaternion, a linear map of its components.

    Returns ``(trajectory, info)`` with ``info["gaps"]`` (the drop-out report, whose
    ``"summary"`` says what was bridged or split), ``info["placement"]`` and ``info["stats"]``
    (:func:`motion_stats` of the result).
    """
    raw = read_tum(path)
    if len(raw.t) < 2:
        raise ValueError(f"{path}: holds one pose; a motion path needs at least two, at different times")
    smooth, gaps = preprocess_with_report(raw, cutoff_hz=cutoff_hz, rate_hz=rate_hz, max_bridge_s=max_bridge_s)
    placed, placement = place_in_lab(
        smooth,
        centre_xy=centre_xy,
        up_axis=up_axis,
        head_height_m=head_height_m,
        ceiling_height_m=ceiling_height_m,
    )
    return placed, {"gaps": gaps, "placement": placement, "stats": motion_stats(placed)}
