"""Tests of the noise analysis (hiball.analysis, ``hiball analyze``) on synthetic series with known
noise and on a short simulated run."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from hiball import analysis, cli, motion


def _traj(t, p, q=None):
    if q is None:
        q = np.tile([0.0, 0.0, 0.0, 1.0], (len(t), 1))
    return motion.Trajectory(np.asarray(t, float), np.asarray(p, float), np.asarray(q, float))


def _small_rotation(rv):
    """Quaternions (xyzw) of small rotation vectors."""
    ang = np.linalg.norm(rv, axis=1, keepdims=True)
    axis = np.where(ang > 0, rv / np.where(ang > 0, ang, 1), 0)
    return np.c_[axis * np.sin(ang / 2), np.cos(ang / 2)]


RNG = np.random.default_rng(7)
N = 20000
T = np.sort(RNG.uniform(0, 20, N))  # irregular times, ~1 kHz
SIGMA_M = 0.2e-3
SIGMA_RAD = math.radians(0.03)


def test_stationary_noise_and_psd_level():
    p = np.array([1.0, 2.0, 1.5]) + RNG.normal(0, SIGMA_M, (N, 3))
    q = _small_rotation(RNG.normal(0, SIGMA_RAD, (N, 3)))
    rep = analysis.analyze(_traj(T, p, q))
    assert rep["stationary"] is True  # detected
    assert rep["noise_position_std_mm"] == pytest.approx(0.2, rel=0.03)
    assert rep["noise_orientation_std_deg"] == pytest.approx(0.03, rel=0.03)
    # White noise: the one-sided PSD integrates to the variance. Linear resampling of irregular
    # samples averages neighbours and lowers it (module doc), so only a band is asked for.
    rate = rep["rate_hz"]
    flat = 2 * (0.2**2) / rate  # mm²/Hz of white noise of 0.2 mm at this rate
    assert 0.5 * flat < rep["psd_position_mm2_per_hz_above_cutoff"] < 1.1 * flat
    f = np.asarray(rep["psd"]["f_hz"])
    assert f[1] == pytest.approx(1 / analysis.SEGMENT_S, rel=0.01)


def test_moving_noise_is_the_highpass_not_the_motion():
    walk = np.stack([0.5 * np.sin(2 * np.pi * 0.3 * T), 0.2 * np.cos(2 * np.pi * 0.5 * T), 1.6 + 0.01 * np.sin(2 * np.pi * 0.7 * T)], axis=1)
    est = walk + RNG.normal(0, SIGMA_M, (N, 3))
    rep = analysis.analyze(_traj(T, est))
    assert rep["stationary"] is False
    assert rep["noise_position_std_mm"] == pytest.approx(0.2, rel=0.05)
    # The plain std of a moving record would be the motion: not given without the truth.
    assert math.isnan(rep["stationary_std_position_mm"]) and "not applicable" in rep["stationary_std_of"]
    # With the truth the series is the tracking error: same noise, and an RMSE.
    rep_t = analysis.analyze(_traj(T, est), _traj(T, walk))
    assert rep_t["truth"] and rep_t["stationary"] is False
    assert rep_t["noise_position_std_mm"] == pytest.approx(0.2, rel=0.05)
    assert rep_t["position_rmse_mm"] == pytest.approx(0.2 * math.sqrt(3), rel=0.05)  # 3-D error length
    # With the truth, position and orientation std are both of the tracking error.
    assert rep_t["stationary_std_of"] == "tracking error"
    assert rep_t["stationary_std_position_mm"] == pytest.approx(0.2, rel=0.05)


def test_short_or_bad_input_is_refused():
    with pytest.raises(ValueError, match="at least 16"):
        analysis.analyze(_traj(T[:10], np.zeros((10, 3))))


def test_cli_analyze_a_simulated_run(tmp_path, capsys):
    out = tmp_path / "run"
    assert cli.main(["simulate", "--path", "walk", "--duration", "6", "--seed", "3", "--out", str(out), "--json"]) == 0
    sim = json.loads(capsys.readouterr().out)
    png = tmp_path / "psd.png"
    rc = cli.main(["analyze", str(out / "estimate.tum"), str(out / "truth.tum"), "--json", "--plot", str(png)])
    assert rc == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["stationary"] is False
    # Same definition as hiball simulate's noise figure (both high-pass the tracking error).
    assert rep["noise_position_std_mm"] == pytest.approx(sim["noise_position_std_mm"], rel=0.05)
    assert png.stat().st_size > 1000 and png.read_bytes()[:4] == b"\x89PNG"
    assert "psd" not in rep
    assert cli.main(["analyze", str(out / "estimate.tum")]) == 0  # truth-free, table output
    assert "high-pass 2 Hz" in capsys.readouterr().out


def test_cli_analyze_bad_file_names_it(tmp_path, capsys):
    bad = tmp_path / "bad.tum"
    bad.write_text("0 0 0 0 0 0 0 1\n0.1 0 0 zero 0 0 0 1\n")
    assert cli.main(["analyze", str(bad)]) == 2
    err = capsys.readouterr().err
    assert str(bad) in err and ":2" in err
