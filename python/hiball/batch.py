"""Batch adjustment of a recording (one Rust call each, ``hiball::batch``): the ceiling survey
(:func:`survey`, every LED position with the ball's trajectory, from every reading) and the
smoother (:func:`smooth`, the LEDs held, the best trajectory the readings allow).

The solver never sees a simulator's truth. For a recording made by ``hiball simulate
--record``, :func:`recorded_lab` rebuilds the simulated lab from what the recording says about
it (path, seed, installation error), and :func:`survey_scores` / :func:`smooth_scores` compare
with its truth."""

from __future__ import annotations

import json
import math
import os
from typing import Any

import numpy as np

from . import metrics
from .fileio import read_text

__all__ = ["survey", "smooth", "check_map", "recorded_lab", "survey_scores", "smooth_scores", "batch_options_default"]


def batch_options_default(mode: str = "survey") -> dict[str, Any]:
    """The solver's defaults (``hiball::batch::BatchOptions``) for a survey, or with ``mode``
    ``"smooth"`` the smoother's (the readings weighted as the filter weighs them)."""
    from ._hiball import batch_options_default_json

    out: dict[str, Any] = json.loads(batch_options_default_json(mode))
    return out


def _adjust(
    path: str | os.PathLike[str], mode: str, *, reference: str | None = None, leds: str | np.ndarray | None = None,
    options: dict[str, Any] | None = None, ball: int = 0, progress: bool = False,
) -> dict[str, Any]:
    from ._hiball import batch_adjust

    p = os.fspath(path)
    if not os.path.isfile(p):
        raise OSError(f"{p}: no such recording")
    opts_json = None
    if options:
        merged = batch_options_default(mode)
        unknown = set(options) - set(merged)
        if unknown:
            raise ValueError(f"batch options: unknown {sorted(unknown)} (known: {sorted(merged)})")
        merged.update(options)
        opts_json = json.dumps(merged)
    held = None
    leds_file: str | None = None
    if isinstance(leds, np.ndarray):
        held = np.ascontiguousarray(leds, dtype=float)
    elif leds is not None:
        leds_file = os.fspath(leds)
    out: dict[str, Any] = dict(
        batch_adjust(
            p, mode,
            reference_json=read_text(reference, "reference LEDs") if reference is not None else None, reference_source=reference,
            leds_json=read_text(leds_file, "LED database") if leds_file is not None else None, leds_source=leds_file,
            options_json=opts_json, ball=int(ball), progress=bool(progress), held_positions_m=held,
        )
    )
    out["fit"] = json.loads(out.pop("fit_json"))
    out["iterations"] = json.loads(out.pop("iterations_json"))
    out["identity"] = json.loads(out.pop("identity_json"))
    out["notes"] = json.loads(out.pop("notes_json"))
    return out


def survey(path: str | os.PathLike[str], *, reference: str | None = None, options: dict[str, Any] | None = None, progress: bool = False) -> dict[str, Any]:
    """Survey the ceiling from the recording ``path``: every LED read in it solved for together
    with the ball's trajectory (``hiball::batch``). The gauge is a prior on every LED at its
    design position with the recorded tracker's installation σ, or with ``reference`` a file of
    surveyed reference LEDs (``{"format": "hiball-reference-leds", "leds": [{"led": i,
    "position_m": [x, y, z], "sigma_m": s}, ...]}``). Returns the solver's dict:
    ``led_positions_m``, ``led_sigma_m`` (each LED's marginal σ per axis), ``led_readings``,
    ``led_database_json`` (the map as the tracker loads it), ``fit`` (the fit check:
    ``passed``, ``reason``, ``chi2_per_dof``, ``bad_leds``), ``iterations``, ``wall_seconds``
    and more."""
    return _adjust(path, "survey", reference=reference, options=options, progress=progress)


def smooth(path: str | os.PathLike[str], *, leds: str | np.ndarray | None = None, ball: int = 0, options: dict[str, Any] | None = None, progress: bool = False) -> dict[str, Any]:
    """Smooth the recording ``path``: the same solver with every LED held at the recording's
    final LED database (or ``leds``: an LED database file, or an N×3 array of positions), giving the best trajectory the
    readings allow. Returns the poses at every recorded estimate in lock of ``ball``
    (``t_s``, ``position_m``, ``quat_xyzw``) beside the recorded ones (``scaat_*``), ``fit``,
    ``iterations`` and ``wall_seconds``."""
    return _adjust(path, "smooth", leds=leds, options=options, ball=ball, progress=progress)


def check_map(path: str | os.PathLike[str], leds: str | np.ndarray, options: dict[str, Any] | None = None) -> dict[str, Any]:
    """Judge the LED database file ``leds`` (or an N×3 array of LED positions) against the readings of the recording ``path``: the
    trajectory solved again with every LED held at the map (:func:`smooth`), and the survey's fit
    check on the result (``passed``, ``reason``, ``chi2_per_dof``, ``bad_leds``: the LEDs whose
    readings do not fit the map)."""
    # Weighted as a survey weighs them (the readings' own noise): a map judged, not a tracker's.
    opts = dict(batch_options_default("survey"), covariance=False, **(options or {}))
    fit: dict[str, Any] = smooth(path, leds=leds, options=opts)["fit"]
    return fit


def recorded_lab(notes: dict[str, Any]) -> Any:
    """The simulated lab a recording of ``hiball simulate --record`` was made in, rebuilt from
    its metadata's notes (path, duration, seed, installation error), or None when the recording
    does not say (a real session, ``hiball serve``) or its layout file is gone."""
    from . import lab as lab_mod

    lab_notes = ((notes or {}).get("notes") or {}).get("lab") if isinstance(notes, dict) else None
    if not isinstance(lab_notes, dict):
        return None
    ceiling = None
    if lab_notes.get("layout"):
        if not os.path.isfile(lab_notes["layout"]):
            return None
        ceiling = lab_mod.Ceiling.from_file(lab_notes["layout"])
    elif not lab_notes.get("built_in_ceiling", True):
        return None
    the_lab, _ = lab_mod.build_lab(
        path=lab_notes["path"], duration_s=float(lab_notes["duration_s"]), seed=int(lab_notes["seed"]), ceiling=ceiling,
        led_error_mm=lab_notes.get("led_error_mm"), up_axis=lab_notes.get("up_axis"),
    )
    return the_lab


def survey_scores(result: dict[str, Any], the_lab: Any, min_readings: int = metrics.MIN_LED_UPDATES) -> dict[str, Any]:
    """The survey's map against the lab's truth: the LED error RMS (mm) of the design positions
    (``initial``), of the recording's own final map (``recorded``, what online autocalibration
    learned) and of the survey (``final``), over LEDs read at least ``min_readings`` times, over
    all read, and after a best-fit rigid motion; the map's frame (the rigid fit's centroid offset
    and rotation)."""
    true = np.asarray(the_lab.true_led_positions(), float)
    design = np.asarray(result["design_positions_m"], float)
    counts = np.asarray(result["led_readings"])
    final = np.asarray(result["led_positions_m"], float)
    cal = metrics.led_calibration(design, true, final, counts, min_readings)
    out: dict[str, Any] = {
        **metrics.led_error_fields(cal),
        "frame_offset_mm": cal["final_rigid_translation_mm"],
        "frame_rotation_deg": cal["final_rigid_rotation_deg"],
        "leds_read": cal["leds_measured"],
        "leds_read_min": cal["leds_measured_min"],
        "min_readings": int(min_readings),
    }
    if "recorded_positions_m" in result:
        rec = metrics.led_calibration(design, true, np.asarray(result["recorded_positions_m"], float), counts, min_readings)
        out["led_error_rms_mm_recorded"] = rec["final_rms_mm"]
        out["led_error_rms_mm_recorded_all_measured"] = rec["final_rms_mm_all_measured"]
        out["led_error_rms_mm_recorded_rigid"] = rec["final_rms_mm_rigid"]
    # How well the map's own σ describes its error: the error over σ per axis, RMS (≈ 1 if honest).
    sig = np.asarray(result["led_sigma_m"], float)
    sel = (counts >= min_readings) & np.all(np.isfinite(sig), axis=1) & np.all(sig > 0, axis=1)
    if sel.any():
        z = (final[sel] - true[sel]) / sig[sel]
        out["led_error_over_sigma_rms"] = float(np.sqrt(np.mean(z * z)))
        out["led_sigma_mm_median"] = float(np.median(np.linalg.norm(sig[sel], axis=1)) * 1e3)
    return out


def _orientation_error_rad(q: np.ndarray, q_true: np.ndarray) -> np.ndarray:
    dot = np.abs(np.sum(np.asarray(q, float) * np.asarray(q_true, float), axis=1))
    return np.asarray(2.0 * np.arccos(np.clip(dot, -1.0, 1.0)), float)


def smooth_scores(result: dict[str, Any], the_lab: Any, ball: int = 0, settle_s: float = 1.0) -> dict[str, Any]:
    """The smoothed trajectory and SCAAT's (the recorded estimates) against the lab's truth at
    the same times, leaving out the first ``settle_s`` seconds (the filter's convergence):
    position RMSE (mm) and orientation RMSE (degrees) of each, and SCAAT's over the batch's."""
    t = np.asarray(result["t_s"], float)
    if len(t) == 0:
        raise ValueError("no smoothed estimate to score")
    sel = t >= t[0] + settle_s
    if not sel.any():
        sel = np.ones(len(t), bool)
    tp = np.empty((len(t), 3))
    tq = np.empty((len(t), 4))
    for i, ti in enumerate(t):
        p, q = the_lab.true_pose(float(ti), int(ball))
        tp[i], tq[i] = p, q

    def rmse(p: np.ndarray, q: np.ndarray) -> tuple[float, float]:
        e = np.linalg.norm(np.asarray(p, float)[sel] - tp[sel], axis=1)
        a = _orientation_error_rad(np.asarray(q, float)[sel], tq[sel])
        return float(np.sqrt(np.mean(e * e)) * 1e3), math.degrees(float(np.sqrt(np.mean(a * a))))

    bp, bo = rmse(result["position_m"], result["quat_xyzw"])
    sp, so = rmse(result["scaat_position_m"], result["scaat_quat_xyzw"])
    return {
        "position_rmse_mm": bp,
        "orientation_rmse_deg": bo,
        "scaat_position_rmse_mm": sp,
        "scaat_orientation_rmse_deg": so,
        "scaat_over_batch_position": sp / bp if bp > 0 else float("nan"),
        "scaat_over_batch_orientation": so / bo if bo > 0 else float("nan"),
        "scored_estimates": int(sel.sum()),
        "settle_s": float(settle_s),
    }
