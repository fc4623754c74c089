"""Tests of the probe and the accuracy experiment (hiball.probe, ``hiball coupon``, paper §6.1.3):
pivot calibration on synthetic poses, the rigid coupon fit, the generated session, and the CLI."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from hiball import cli, metrics, probe

PIVOT = np.array([2.5, 1.8, 1.0])


def _pivot_poses(tip_in_ball, n=400, seed=0, spread_deg=25.0):
    """Poses that put ``tip_in_ball`` exactly on PIVOT, orientations spread about two axes."""
    rng = np.random.default_rng(seed)
    rot = Rotation.from_rotvec(rng.normal(0, math.radians(spread_deg), (n, 3)))
    pos = PIVOT - rot.apply(tip_in_ball)
    return pos, rot.as_quat()


def test_pivot_calibration_is_exact_on_exact_poses():
    tip = np.array([0.003, -0.002, -0.18])
    pos, q = _pivot_poses(tip)
    cal = probe.pivot_calibrate(pos, q)
    assert np.allclose(cal["tip_in_ball_m"], tip, atol=1e-12)
    assert np.allclose(cal["pivot_in_world_m"], PIVOT, atol=1e-12)
    assert cal["residual_rms_m"] < 1e-12
    assert cal["poses"] == 400


@settings(max_examples=25, deadline=None)
@given(
    tip=st.tuples(*[st.floats(-0.3, 0.3) for _ in range(3)]).filter(lambda v: np.linalg.norm(v) > 0.01),
    seed=st.integers(0, 2**32 - 1),
)
def test_pivot_calibration_recovers_any_offset(tip, seed):
    pos, q = _pivot_poses(np.array(tip), n=60, seed=seed)
    cal = probe.pivot_calibrate(pos, q)
    assert np.allclose(cal["tip_in_ball_m"], tip, atol=1e-9)


def test_pivot_calibration_with_noise_is_close_and_reports_the_noise():
    tip = np.array([0.0, 0.0, -0.18])
    pos, q = _pivot_poses(tip, n=5000, seed=3)
    rng = np.random.default_rng(4)
    sigma = 0.3e-3
    noisy_pos = pos + rng.normal(0, sigma, pos.shape)
    cal = probe.pivot_calibrate(noisy_pos, q)
    # 5,000 poses: the offset is good to a few hundredths of a millimetre.
    assert np.linalg.norm(cal["tip_in_ball_m"] - tip) < 0.05e-3
    # The residual is the position noise: sqrt(3) sigma in 3-D, less the 6 fitted parameters.
    assert cal["residual_rms_m"] == pytest.approx(math.sqrt(3) * sigma, rel=0.05)


def test_pivot_calibration_refuses_degenerate_motion():
    tip = np.array([0.0, 0.0, -0.18])
    # Spinning about the probe's own axis only: the offset along the axis is not observable.
    angles = np.linspace(0, 2 * np.pi, 200)
    rot = Rotation.from_rotvec(np.c_[np.zeros(200), np.zeros(200), angles])
    with pytest.raises(ValueError, match="two axes"):
        probe.pivot_calibrate(PIVOT - rot.apply(tip), rot.as_quat())
    with pytest.raises(ValueError, match="at least 3"):
        probe.pivot_calibrate(np.zeros((2, 3)), np.tile([0, 0, 0, 1.0], (2, 1)))
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        probe.pivot_calibrate(np.zeros((5, 2)), np.tile([0, 0, 0, 1.0], (5, 1)))


def test_coupon_holes_follow_the_paper():
    holes = probe.coupon_holes()
    assert holes.shape == (27, 3)
    # The mount (hole 14) is the centre; neighbours 1.5 in apart; 3 x 9 spans 8 x 2 pitches.
    assert np.allclose(holes[probe.MOUNT_HOLE - 1], 0.0)
    assert np.linalg.norm(holes[1] - holes[0]) == pytest.approx(0.0381)
    assert np.linalg.norm(holes[9] - holes[0]) == pytest.approx(0.0381)
    assert np.ptp(holes, axis=0) == pytest.approx([8 * 0.0381, 2 * 0.0381, 0.0])


def test_coupon_fit_recovers_a_known_rigid_transform():
    ideal = probe.coupon_holes()
    rot = Rotation.from_rotvec([0.1, -0.2, 1.3])
    t = np.array([2.0, 3.0, 1.0])
    measured = rot.apply(ideal) + t
    fit = probe.fit_coupon(measured, ideal)
    assert np.allclose(fit["R"], rot.as_matrix(), atol=1e-12)
    assert np.allclose(fit["t"], t, atol=1e-12)
    assert fit["max_error_m"] < 1e-12
    # With one hole pushed off the plane by 1 mm the fit spreads it, and the mean error is the
    # mean distance left (known closely: the rest absorbs only a little).
    bumped = measured.copy()
    bumped[4] += rot.apply([0.0, 0.0, 1e-3])
    fit = probe.fit_coupon(bumped, ideal)
    assert 0.8e-3 < fit["errors_m"][4] < 1e-3
    assert fit["max_error_m"] == fit["errors_m"][4]
    with pytest.raises(ValueError, match="both be"):
        probe.fit_coupon(measured[:5], ideal)


def test_session_keeps_the_tip_in_each_dimple():
    s = probe.coupon_session((2.0, 2.0), seed=5)
    assert len(s.press_s) == 26 and probe.MOUNT_HOLE not in s.press_hole
    # world_from_ball * tip_in_ball is the true tip, everywhere.
    assert np.allclose(probe.tip_in_world(s.position_m, s.quat_xyzw, s.tip_in_ball_m), s.tip_m, atol=1e-12)
    holes = s.holes_in_world_m
    for (a, b), hole in zip(s.dwell_s, s.press_hole):
        sel = (s.t_s >= a) & (s.t_s < b)
        # Seated: only the tip play (20 um per axis) moves it.
        assert np.abs(s.tip_m[sel] - holes[hole - 1]).max() < 0.15e-3
    # During the pivot the tip stays in its dimple while the probe turns by tens of degrees.
    a, b = s.pivot_window_s
    sel = (s.t_s >= a) & (s.t_s < b)
    assert np.abs(s.tip_m[sel] - holes[s.pivot_hole - 1]).max() < 0.15e-3
    tilt = np.degrees(np.arccos(metrics.quat_rotate(s.quat_xyzw[sel], np.array([0.0, 0.0, 1.0]))[:, 2]))
    assert tilt.min() < 14 and tilt.max() > 30
    # The generated poses pivot-calibrate to the true offset (only tip play and tremor in them).
    cal = probe.pivot_calibrate(s.position_m[sel], s.quat_xyzw[sel])
    assert np.linalg.norm(cal["tip_in_ball_m"] - s.tip_in_ball_m) < 0.05e-3


def test_sample_presses_takes_the_estimates_while_the_button_is_down():
    t = np.arange(0, 1, 0.001)
    idx = probe.sample_presses(t, [0.1, 0.5], hold_s=0.01)
    assert [len(i) for i in idx] == [10, 10] and idx[0][0] == 100
    assert [len(i) for i in probe.sample_presses(t, [0.1], hold_s=0.0)] == [1]
    with pytest.raises(ValueError, match="after the last estimate"):
        probe.sample_presses(t, [2.0])


def test_cli_coupon_json_runs_and_meets_the_paper():
    out = cli_json(["coupon", "--json", "--seed", "1"])
    for key in ("mean_error_mm", "max_error_mm", "pivot", "with_true_offset", "single_estimate"):
        assert key in out
    assert out["pivot"]["pivot_residual_rms_mm"] > 0 and out["pivot"]["tip_offset_error_mm"] > 0
    assert len(out["errors_mm"]) == 26
    assert out["max_error_mm"] >= out["mean_error_mm"] > 0
    # The acceptance figure (§6.1.3): at most 0.5 mm mean in simulation.
    assert out["mean_error_mm"] <= 0.5
    assert out["tracking"]["lost_lock"] == 0


def cli_json(argv):
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert cli.main(argv) == 0
    return json.loads(buf.getvalue())


def test_cli_coupon_bad_input_names_it(capsys):
    # Refused while the command line is parsed, before the session runs: a usage error.
    with pytest.raises(SystemExit) as e:
        cli.main(["coupon", "--leds", "/nonexistent/leds.json"])
    assert e.value.code == 2
    assert "/nonexistent/leds.json" in capsys.readouterr().err
