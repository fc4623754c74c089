"""Tests of the simulated bench-top calibration (hiball.calibrate, ``hiball calibrate``) and of the
tracker using its file (``hiball simulate --camera-file``)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hiball import calibrate as cal
from hiball import cli
from hiball.ball import CameraModel, HiBall, TrueOptics

BALL = HiBall.design()
SIDE = float(BALL.lepd_active_side_m)


@settings(max_examples=200, deadline=None)
@given(st.floats(-1, 1), st.floats(-1, 1), st.floats(0.05, 1))
def test_goniometer_angles_round_trip(x, y, z):
    d = np.array([[x, y, z]])
    d /= np.linalg.norm(d)
    a, b = cal.angles_from_direction(d)
    assert np.allclose(cal.direction_from_angles(a, b), d, atol=1e-12)


def test_zero_angles_point_the_led_along_ball_z():
    assert np.allclose(cal.direction_from_angles(np.zeros(1), np.zeros(1)), [[0, 0, 1]])


def _view_directions(view, spacing_rad, half_width_fov):
    axis = np.asarray(BALL.view_axes()[view], float)
    e1, e2 = cal._perpendicular_pair(axis)
    half = half_width_fov * math.tan(0.5 * math.radians(float(BALL.fov_deg()[view])))
    x = np.arange(-math.ceil(half / spacing_rad), math.ceil(half / spacing_rad) + 1) * spacing_rad
    gx, gy = np.meshgrid(x, x, indexing="ij")
    d = axis[None, :] + gx.reshape(-1, 1) * e1 + gy.reshape(-1, 1) * e2
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def _ideal_samples(view, distances):
    optics = TrueOptics.ideal()
    d = _view_directions(view, math.radians(0.1), 1.3)
    pts = np.concatenate([r * d for r in distances])
    uv, _, _ = optics.image(view, pts)
    ok = np.isfinite(uv[:, 0])
    return pts[ok], uv[ok]


@pytest.mark.parametrize("view", [0, 7, 20])
def test_fits_reproduce_the_design_pinhole_on_ideal_optics(view):
    design = CameraModel.pinhole().view_matrix(view)
    pts, uv = _ideal_samples(view, (1.5, 3.0))
    v = cal.fit_dlt(pts, uv)
    assert np.allclose(v, design, atol=1e-9)
    pts, uv = _ideal_samples(view, (3.0,))
    centre = BALL.lens_centres()[BALL.views[view]["lens"]]
    v = cal.fit_with_centre(pts, uv, centre)
    assert np.allclose(v, design, atol=1e-9)
    assert np.allclose(cal.project(v, pts), uv, atol=1e-12)


def test_single_distance_dlt_is_degenerate_but_the_centred_fit_is_not():
    # Why fit_with_centre exists: one LED distance puts the samples on a sphere cap, and the full
    # DLT, fitted to noisy data, loses the centre of projection.
    optics = TrueOptics.unit(seed=5)
    pts, uv, _ = cal.measure_view(optics, 0, cal.BenchConfig(repeats=5), seed=3)
    lens = BALL.lens_centres()[0]
    v_dlt = cal.fit_dlt(pts, uv)
    c_dlt = -np.linalg.solve(v_dlt[:, :3], v_dlt[:, 3])
    v_c = cal.fit_with_centre(pts, uv, lens)
    c_c = -np.linalg.solve(v_c[:, :3], v_c[:, 3])
    assert np.linalg.norm(c_dlt - lens) > 0.01
    assert np.linalg.norm(c_c - lens) < 1e-9


def _bilinear_field(uv):
    return np.stack([1e-5 + 3e-3 * uv[:, 0] - 2e-3 * uv[:, 1] + 0.7 * uv[:, 0] * uv[:, 1], -2e-6 + 1e-3 * uv[:, 1]], axis=1)


def test_table_fits_recover_a_smooth_field_through_the_runtime_lookup():
    rng = np.random.default_rng(4)
    uv = rng.uniform(-SIDE / 2, SIDE / 2, (20000, 2))
    dev = _bilinear_field(uv)
    probe = rng.uniform(-SIDE / 2, SIDE / 2, (500, 2))
    for table in (cal.fit_table(uv, dev, SIDE, smoothing=1e-3), cal.scan_convert(uv, dev, SIDE)):
        assert table.shape == (25, 25, 2)
        model = cal.model_from_parts([CameraModel.pinhole().view_matrix(v) for v in range(26)], [table] * 26, SIDE)
        got = model.deviation(3, probe)
        assert np.abs(got - _bilinear_field(probe)).max() < 2e-8


def test_scan_convert_fills_empty_nodes_and_refuses_no_data():
    uv = np.array([[0.0, 0.0]] * 5)
    t = cal.scan_convert(uv, np.full((5, 2), 1e-6), SIDE)
    assert np.allclose(t, 1e-6)
    with pytest.raises(ValueError, match="no sample"):
        cal.scan_convert(np.array([[1.0, 1.0]]), np.zeros((1, 2)), SIDE)
    with pytest.raises(ValueError, match="no sample"):
        cal.fit_table(np.zeros((0, 2)), np.zeros((0, 2)), SIDE)
    with pytest.raises(ValueError, match="not finite"):
        cal.fit_table(np.array([[np.nan, 0.0]]), np.zeros((1, 2)), SIDE)


def test_model_from_parts_validates():
    mats = [CameraModel.pinhole().view_matrix(v) for v in range(26)]
    tables = [np.zeros((25, 25, 2))] * 26
    m = cal.model_from_parts(mats, tables, SIDE)
    assert m.to_json() == CameraModel.pinhole().to_json()
    with pytest.raises(ValueError, match="view 0: view_matrix third row is zero"):
        cal.model_from_parts([np.zeros((3, 4))] + mats[1:], tables, SIDE)
    with pytest.raises(ValueError, match="view 1: table must be"):
        cal.model_from_parts(mats, [tables[0], np.zeros((24, 25, 2))] + tables[2:], SIDE)
    with pytest.raises(ValueError, match="expected 26 views"):
        cal.model_from_parts(mats[:3], tables, SIDE)


def test_bench_on_ideal_optics_recovers_the_pinhole():
    # A perfect goniometer and ideal optics: only the sensor noise (averaged over 100 repeats)
    # remains, so the fitted pinhole is arc-second exact and the table adds little.
    ideal = TrueOptics.ideal()
    res = cal.calibrate(ideal, cal.BenchConfig(repeats=100, goniometer_sigma_arcsec=0.0, spacing_arcmin=20.0), BALL)
    assert cal.ray_errors_arcsec(res.model.without_tables(), ideal, BALL, rays_per_view=100)["rms"] < 2.0
    assert cal.ray_errors_arcsec(res.model, ideal, BALL, rays_per_view=100)["rms"] < 5.0


@pytest.fixture(scope="module")
def bench():
    optics = TrueOptics.unit(seed=11)
    return optics, cal.calibrate(optics, cal.BenchConfig(repeats=20, seed=3), BALL)


def test_bench_calibration_table_cuts_the_ray_error(bench):
    optics, res = bench
    assert len(res.samples_per_view) == 26
    assert 1800 < min(res.samples_per_view) and max(res.samples_per_view) < 3000  # "about 2,500"
    before = cal.ray_errors_arcsec(res.model.without_tables(), optics, BALL, rays_per_view=150)
    after = cal.ray_errors_arcsec(res.model, optics, BALL, rays_per_view=150)
    design = cal.ray_errors_arcsec(CameraModel.pinhole(), optics, BALL, rays_per_view=150)
    assert before["rms"] > 60.0  # the pinhole alone is arc-minutes wrong
    assert after["rms"] * 5 < before["rms"]
    assert after["rms_secondary"] * 5 < before["rms_secondary"]
    assert design["rms"] > before["rms"]
    # JSON round trip: what the tracker loads is what was fitted.
    back = CameraModel.from_json(res.model.to_json(), "x")
    assert np.allclose(back.deviation_table(5), res.model.deviation_table(5), rtol=1e-14, atol=0)


def test_bench_config_keeps_only_overrides_and_refuses_unknown_keys():
    cfg = cal.BenchConfig(repeats=7)
    assert json.loads(cfg.to_json()) == {"repeats": 7}
    assert cfg.repeats == 7 and cfg.spacing_arcmin == 6.0  # the Rust default
    with pytest.raises(ValueError, match="unknown bench config key 'repets'"):
        cal.BenchConfig(repets=7)
    with pytest.raises(ValueError, match="seed"):
        cal.BenchConfig(seed=-1)
    with pytest.raises(ValueError, match="repeats"):
        cal.calibrate(TrueOptics.ideal(), cal.BenchConfig(repeats=0))


def test_cli_calibrate_writes_the_default_camera_of_its_lab(tmp_path, capsys, monkeypatch):
    # `hiball calibrate --seed N` with the default bench is the model `--camera bench` (the
    # default) tracks with: the same unit, the same bench, the same noise.
    from hiball import lab

    monkeypatch.setenv("HIBALL_CACHE_DIR", str(tmp_path / "cache"))
    out = tmp_path / "cam.json"
    assert cli.main(["calibrate", "--out", str(out), "--seed", "4", "--json"]) == 0
    capsys.readouterr()
    the_lab, _ = lab.build_lab(path="stationary", duration_s=1.0, seed=4)
    assert CameraModel.read_json(out).to_json() == the_lab.camera_model("bench").to_json()
    assert the_lab.camera_model().to_json() == the_lab.camera_model("bench").to_json()
    assert the_lab.camera_model("true-optics").to_json() != the_lab.camera_model("bench").to_json()
    assert list((tmp_path / "cache").glob("bench-*.json"))  # cached


def test_cli_simulate_camera_and_camera_file_together_is_an_error(tmp_path, capsys):
    cam = tmp_path / "cam.json"
    CameraModel.pinhole().write_json(cam)
    rc = cli.main(["simulate", "--duration", "0.5", "--camera", "design-pinhole", "--camera-file", str(cam)])
    assert rc == 2
    err = capsys.readouterr().err
    assert "--camera design-pinhole" in err and "--camera-file" in err


def test_calibration_is_deterministic_for_a_seed():
    optics = TrueOptics.unit(seed=2)
    cfg = cal.BenchConfig(repeats=2, spacing_arcmin=15.0, seed=9)
    a = cal.calibrate(optics, cfg, BALL).model.to_json()
    assert a == cal.calibrate(optics, cfg, BALL).model.to_json()
    assert a != cal.calibrate(optics, cal.BenchConfig(repeats=2, spacing_arcmin=15.0, seed=10), BALL).model.to_json()


def test_cli_calibrate_then_simulate_with_the_file(tmp_path, capsys):
    out = tmp_path / "cam.json"
    rc = cli.main(["calibrate", "--out", str(out), "--seed", "2", "--repeats", "5", "--no-progress", "--json"])
    assert rc == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["ray_error_after_table_rms_arcsec"] * 4 < rep["ray_error_before_table_rms_arcsec"]
    assert rep["measurements"] == rep["rays_total"] * 5
    model = CameraModel.read_json(out)
    assert model.deviation_table(0).shape == (25, 25, 2)

    def sim(*extra):
        assert cli.main(["simulate", "--path", "walk", "--duration", "3", "--seed", "2", "--json", *extra]) == 0
        return json.loads(capsys.readouterr().out)

    with_file = sim("--camera-file", str(out))
    assert with_file["config"]["camera"] == f"file:{out}"
    assert with_file["lost_lock"] == 0
    default = sim()
    assert with_file["position_rmse_mm"] != default["position_rmse_mm"]  # the file was used
    assert with_file["position_rmse_mm"] < 5.0


def test_cli_simulate_bad_camera_file_names_it(tmp_path, capsys):
    bad = tmp_path / "bad.json"
    bad.write_text('{\n  "format": "hiball-camera-model",\n  "version": 2,\n  "views": []\n}\n')
    rc = cli.main(["simulate", "--duration", "1", "--camera-file", str(bad)])
    assert rc == 2
    err = capsys.readouterr().err
    assert str(bad) in err and ":3:" in err


def test_cli_calibrate_rejects_bad_repeats(tmp_path, capsys):
    assert cli.main(["calibrate", "--out", str(tmp_path / "c.json"), "--repeats", "0", "--no-progress"]) == 2
    assert "--repeats" in capsys.readouterr().err


def test_the_calibrated_unit_is_the_one_simulate_tracks_with():
    # `hiball calibrate --seed N` calibrates ball 0 of the lab `hiball simulate --seed N` builds,
    # whatever its path: the optics are drawn from the lab seed alone.
    from hiball import lab

    a, _ = lab.build_lab(path="stationary", duration_s=1.0, seed=3)
    b, _ = lab.build_lab(path="walk", duration_s=5.0, seed=3)
    c, _ = lab.build_lab(path="walk", duration_s=5.0, seed=4)
    assert a.true_optics(0).to_json() == b.true_optics(0).to_json()
    assert a.true_optics(0).to_json() != c.true_optics(0).to_json()
