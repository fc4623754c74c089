"""Recordings at simulation speed (``hiball simulate --record``), the ceiling survey and the
smoother (``hiball survey`` / ``hiball smooth``, ``hiball::batch``): a recording replays bit
for bit, a survey of a few seconds of walking lowers the LED map's error and its map passes the
fit check while a corrupted one does not, the smoother does at least as well as SCAAT on the
same readings, and bad input gets one clear line."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from hiball import batch, record
from hiball.commands.simulate import run_path_streamed

SEED = 21
DURATION_S = 3.0


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("survey") / "walk.mcap"
    summary, run, _ = run_path_streamed("walk", DURATION_S, SEED, record=str(path))
    assert run["record"]["path"] == str(path)
    assert run["record"]["measurements"] > 1000
    return path


@pytest.fixture(scope="module")
def surveyed(recording: Path) -> dict:
    return batch.survey(recording)


def test_a_simulated_recording_replays_bit_for_bit(recording: Path) -> None:
    report = record.replay(str(recording))
    assert report["estimates"] > 1000
    assert report["identical"] == report["estimates"]
    assert not report["truncated"]


def test_recording_refuses_an_existing_file_and_leaves_no_partial_file(tmp_path: Path) -> None:
    existing = tmp_path / "r.mcap"
    existing.write_bytes(b"an earlier recording")
    with pytest.raises(ValueError, match="exists"):
        run_path_streamed("walk", 0.5, SEED, record=str(existing))
    assert existing.read_bytes() == b"an earlier recording"
    # A run that fails (a start time past the path's end is refused in Rust) leaves nothing.
    target = tmp_path / "failed.mcap"
    with pytest.raises(ValueError):
        run_path_streamed("walk", 0.5, SEED, record=str(target), camera="no-such-camera")
    assert not target.exists()
    assert not list(tmp_path.glob(".failed.mcap.tmp-*"))


def test_a_survey_lowers_the_led_error_and_its_map_fits(recording: Path, surveyed: dict, tmp_path: Path) -> None:
    assert surveyed["fit"]["passed"], surveyed["fit"]["reason"]
    the_lab = batch.recorded_lab(surveyed["notes"])
    assert the_lab is not None
    s = batch.survey_scores(surveyed, the_lab, min_readings=20)
    # The design is ~5 mm off (3 mm per axis); online autocalibration learned some of it in
    # these few seconds; the survey of the same readings must do much better than both (3 s:
    # about 5.0, 3.2 and 1.3 mm), and its σ must describe its error (error/σ about 0.8).
    assert s["led_error_rms_mm_final"] < 0.5 * s["led_error_rms_mm_recorded"]
    assert s["led_error_rms_mm_final"] < 0.35 * s["led_error_rms_mm_initial"]
    assert 0.3 < s["led_error_over_sigma_rms"] < 2.0
    sig = np.asarray(surveyed["led_sigma_m"])
    read = np.asarray(surveyed["led_readings"]) > 0
    assert np.all(np.isfinite(sig[read])) and np.all(sig[read] > 0)
    # Its map loads as an LED database and fits the readings; the same map with a few LEDs
    # moved by 2 mm does not, and the check names them (1 mm is caught too).
    good = tmp_path / "leds.json"
    good.write_text(surveyed["led_database_json"])
    assert batch.check_map(recording, str(good))["passed"]
    counts = np.asarray(surveyed["led_readings"]).astype(np.int64)
    moved = [int(i) for i in np.argsort(-counts)[:5]]
    positions = np.array(surveyed["led_positions_m"], float)
    positions[moved, 0] += 2e-3
    fit = batch.check_map(recording, positions)
    assert not fit["passed"]
    named = {b[0] for b in fit["bad_leds"]}
    assert set(moved) <= named, (moved, fit["reason"])


def test_the_smoother_does_at_least_as_well_as_scaat_on_the_same_readings(tmp_path: Path) -> None:
    # Ten seconds: after three the online map (which the smoother holds) is still millimetres
    # off, and both trajectories' error is the map's.
    path = tmp_path / "walk10.mcap"
    run_path_streamed("walk", 10.0, SEED + 1, record=str(path))
    r = batch.smooth(path)
    assert r["fit"]["readings_fit"], r["fit"]["reason"]
    the_lab = batch.recorded_lab(r["notes"])
    s = batch.smooth_scores(r, the_lab, settle_s=0.5)
    assert s["position_rmse_mm"] <= s["scaat_position_rmse_mm"], s


def _cli(args: list[str], cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "hiball.cli", *args], cwd=cwd, capture_output=True, text=True, timeout=120)


def test_bad_recordings_get_one_line_naming_the_file(recording: Path, tmp_path: Path) -> None:
    (tmp_path / "not.mcap").write_text("not a recording\n")
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(recording.read_bytes()[: recording.stat().st_size // 2])
    for cmd, extra in (("survey", ["--out", "l.json"]), ("smooth", ["--out", "s.tum"])):
        for name, what in (("not.mcap", "not an MCAP"), ("cut.mcap", "truncated")):
            r = _cli([cmd, name, *extra], tmp_path)
            assert r.returncode == 2, r.stderr
            lines = r.stderr.strip().splitlines()
            assert len(lines) == 1 and name in lines[0] and what in lines[0], r.stderr
            assert "Traceback" not in r.stderr
    assert not (tmp_path / "l.json").exists() and not (tmp_path / "s.tum").exists()
