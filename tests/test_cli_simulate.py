"""Tests of ``hiball simulate`` and ``hiball demo`` (short runs: a few simulated seconds)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from hiball import cli, motion

from shared_paths import SHARED

TUM = SHARED / "motion" / "tum_fr1_xyz.tum"

REQUIRED = [
    "estimates_per_second",
    "updates",
    "rejected",
    "rejected_by_reason",
    "position_rmse_mm",
    "orientation_rmse_deg",
    "position_peak_mm",
    "error_metric_rss",
    "error_metric_peak",
    "noise_position_std_mm",
    "noise_orientation_std_deg",
    "led_error_rms_mm_initial",
    "led_error_rms_mm_final",
    "lost_lock",
    "wall_seconds",
    "path",
]


def run_json(capsys, *args: str) -> dict:
    rc = cli.main(["simulate", *args, "--json"])
    out = capsys.readouterr().out
    assert rc == 0
    return json.loads(out)  # exactly one JSON object: anything else fails to parse


def test_simulate_json_fields_present_and_sane(capsys):
    s = run_json(capsys, "--path", "walk", "--duration", "3", "--seed", "2")
    for key in REQUIRED:
        assert key in s, key
    assert s["estimates_per_second"] > 2000
    assert s["updates"] > 0.9 * 3 * 2000
    assert s["rejected"] == sum(s["rejected_by_reason"].values())
    for key in ("position_rmse_mm", "orientation_rmse_deg", "position_peak_mm", "error_metric_rss", "error_metric_peak", "noise_position_std_mm", "noise_orientation_std_deg", "wall_seconds"):
        assert isinstance(s[key], float) and math.isfinite(s[key]) and s[key] >= 0, key
    assert s["position_peak_mm"] >= s["position_rmse_mm"]
    assert s["position_rmse_mm"] < 50  # tracking, not lost
    assert s["lost_lock"] == 0
    assert s["path"]["name"] == "walk" and s["path"]["source"] == "built-in"
    assert s["path"]["duration_s"] == 3.0
    assert s["config"]["use_autocal"] is True and s["config"]["seed"] == 2


def test_simulate_same_seed_same_figures(capsys):
    a = run_json(capsys, "--path", "slow", "--duration", "2", "--seed", "5")
    b = run_json(capsys, "--path", "slow", "--duration", "2", "--seed", "5")
    for key in ("updates", "position_rmse_mm", "error_metric_rss", "led_error_rms_mm_final"):
        assert a[key] == b[key]


def test_simulate_out_writes_readable_files(capsys, tmp_path):
    out = tmp_path / "run"
    s = run_json(capsys, "--path", "walk", "--duration", "2", "--out", str(out))
    est = motion.read_tum(out / "estimate.tum")
    tru = motion.read_tum(out / "truth.tum")
    assert len(est.t) == len(tru.t) == s["estimates"]
    assert np.array_equal(est.t, tru.t) and np.all(np.diff(est.t) > 0)
    err_mm = np.linalg.norm(est.pos - tru.pos, axis=1) * 1e3
    assert np.sqrt(np.mean(err_mm[est.t > est.t[0] + s["settle_s"]] ** 2)) == pytest.approx(s["position_rmse_mm"], rel=1e-6)
    db = json.loads((out / "leds.json").read_text())
    assert db["format"] == "hiball-led-database"
    assert not list(out.glob(".*.tmp-*"))  # no temporary files left behind
    assert json.loads((out / "manifest.json").read_text())["complete"] is True


def test_no_autocal_leaves_the_leds_alone(capsys):
    on = run_json(capsys, "--path", "walk", "--duration", "2", "--led-error-mm", "5")
    off = run_json(capsys, "--path", "walk", "--duration", "2", "--led-error-mm", "5", "--no-autocal")
    assert off["config"]["use_autocal"] is False
    assert off["led_error_rms_mm_final"] == pytest.approx(off["led_error_rms_mm_initial"], rel=1e-12)
    assert on["led_error_rms_mm_final"] != pytest.approx(on["led_error_rms_mm_initial"], rel=1e-3)
    assert off["config"]["led_error_mm"] == pytest.approx(5.0)


def test_single_model_flag_reaches_the_tracker(capsys):
    multi = run_json(capsys, "--path", "slow", "--duration", "2")
    single = run_json(capsys, "--path", "slow", "--duration", "2", "--single-model")
    assert multi["config"]["filter_models"] == [1.0, 0.1, 0.01]
    assert single["config"]["filter_models"] == [1.0]
    # Same lab, same seed, another filter: the estimates differ (and stay sane).
    assert multi["position_rmse_mm"] != pytest.approx(single["position_rmse_mm"], rel=1e-6)
    assert single["position_rmse_mm"] < 5.0


def test_camera_choice_reaches_the_tracker(capsys):
    cal = run_json(capsys, "--path", "stationary", "--duration", "2", "--led-error-mm", "0", "--no-autocal")
    pin = run_json(capsys, "--path", "stationary", "--duration", "2", "--led-error-mm", "0", "--no-autocal", "--camera", "design-pinhole")
    assert pin["config"]["camera"] == "design-pinhole"
    assert pin["position_rmse_mm"] > 3 * cal["position_rmse_mm"]


def test_stationary_noise_is_plain_std(capsys):
    s = run_json(capsys, "--path", "stationary", "--duration", "2")
    assert s["path"]["stationary"] is True
    assert s["noise_method"].startswith("standard deviation")
    assert s["noise_edge_s"] == 0.0


def test_human_table(capsys):
    assert cli.main(["simulate", "--path", "stationary", "--duration", "2"]) == 0
    out = capsys.readouterr().out
    assert "estimates/s" in out and "error metric" in out and "LED error" in out


def test_bad_path_name_lists_the_built_in_names(capsys):
    assert cli.main(["simulate", "--path", "no-such-path", "--duration", "1"]) == 2
    err = capsys.readouterr().err
    assert "no-such-path" in err
    for name in motion.GENERATED_PATH_NAMES:
        assert name in err


@pytest.mark.parametrize("args", [["--duration", "abc"], ["--duration", "-2"], ["--duration", "nan"], ["--led-error-mm", "-1"], ["--seed", "x"], ["--camera", "fisheye"]])
def test_bad_numbers_exit_2(capsys, args):
    with pytest.raises(SystemExit) as e:
        cli.main(["simulate", "--path", "walk", *args])
    assert e.value.code == 2
    assert "error" in capsys.readouterr().err


def test_tum_file_runs(capsys):
    if not TUM.is_file():
        pytest.skip(f"{TUM} absent")
    s = run_json(capsys, "--path", str(TUM), "--duration", "2")
    assert s["path"]["source"] == "file"
    assert "drop-out" in s["path"]["drop_outs"]
    assert s["path"]["duration_s"] == 2.0
    assert s["estimates_per_second"] > 2000 and s["lost_lock"] == 0
    assert math.isfinite(s["position_rmse_mm"])


def test_duration_is_capped_by_a_short_file(capsys, tmp_path):
    if not TUM.is_file():
        pytest.skip(f"{TUM} absent")
    s = run_json(capsys, "--path", str(TUM), "--duration", "1000")
    assert s["path"]["duration_s"] == pytest.approx(s["path"]["path_duration_s"])
    assert s["path"]["duration_requested_s"] == 1000.0


def test_demo_writes_its_plots(capsys, tmp_path):
    out = tmp_path / "demo"
    assert cli.main(["demo", "--duration", "2", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "Ours beside the paper" in text and str(out) in text
    from hiball.commands.demo import TABLE_WIDTH

    # Readable in a terminal: no line padded with trailing spaces, none wider than the tables'
    # width (the folder's name, which the user chose, aside).
    for line in text.splitlines():
        assert line == line.rstrip(), repr(line)
        assert len(line) <= TABLE_WIDTH or str(out) in line, line
    for path in ("stationary", "slow", "walk", "vigorous"):
        for plot in ("position-error", "orientation-error", "noise-spectrum", "led-error", "top-view"):
            f = out / f"{path}-{plot}.png"
            assert f.is_file() and f.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", f
    report = json.loads((out / "demo.json").read_text())
    assert {r["quantity"] for r in report["comparison"]} >= {"estimate rate", "latency", "noise, still", "noise, moving", "LED calibration", "lost lock"}
    assert (out / "summary.md").read_text().startswith("# hiball demo")
    # One set: the manifest lists every file written, with its hash, and the run finished.
    import hashlib

    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["complete"] is True
    written = sorted(p.name for p in out.iterdir() if p.name != "manifest.json")
    assert sorted(manifest["files"]) == written
    for name, f in manifest["files"].items():
        assert hashlib.sha256((out / name).read_bytes()).hexdigest() == f["sha256"], name
    # The demo's learned LED map, changed afterwards, is refused as --leds.
    leds = out / "walk-leds.json"
    leds.write_text(leds.read_text().replace("1", "2", 1))
    assert cli.main(["simulate", "--duration", "0.5", "--leds", str(leds)]) == 2
    assert "walk-leds.json" in capsys.readouterr().err


def test_demo_json_and_bad_path(capsys, tmp_path):
    assert cli.main(["demo", "--duration", "2", "--paths", "stationary", "--out", str(tmp_path / "d"), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert list(report["paths"]) == ["stationary"]
    assert cli.main(["demo", "--duration", "1", "--paths", "jog", "--out", str(tmp_path / "e")]) == 2
    assert "jog" in capsys.readouterr().err


def test_very_short_run_reports_no_noise_figure(capsys):
    s = run_json(capsys, "--path", "walk", "--duration", "0.05")
    assert s["path"]["stationary"] is False
    assert s["noise_position_std_mm"] is None and "too short" in s["noise_method"]
    assert math.isfinite(s["position_rmse_mm"])
