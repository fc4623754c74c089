"""What a new user meets in the first hour: exceptions that cross process boundaries, errors that
name the input, warnings where a result is worse, and output fit for logs and terminals."""

from __future__ import annotations

import json
import pickle
import subprocess
import sys

import pytest

import hiball
from hiball import lab, motion, tune
from hiball.commands import demo
from hiball.commands.simulate import autocal_note

EXCEPTIONS = [hiball.ParseError, hiball.InvalidInputError, hiball.LimitError, hiball.HiballIOError]


@pytest.mark.parametrize("cls", EXCEPTIONS, ids=lambda c: c.__name__)
def test_exceptions_pickle_with_their_message(cls):
    assert cls.__module__ == "hiball._hiball"
    e = cls("walk.tum:3: expected 8 fields")
    back = pickle.loads(pickle.dumps(e))
    assert type(back) is cls and str(back) == str(e)


def test_a_raised_parse_error_pickles():
    with pytest.raises(hiball.ParseError) as info:
        motion.parse_tum("0 1 2 3 0 0 0\n", "bad.tum")
    back = pickle.loads(pickle.dumps(info.value))
    assert isinstance(back, hiball.ParseError) and isinstance(back, ValueError)
    assert str(back) == str(info.value) and str(back).startswith("bad.tum:1:")


def test_exceptions_survive_a_dask_worker():
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        with distributed.Client(cluster) as client:
            future = client.submit(motion.parse_tum, "0 1 2 3 0 0 0\n", "bad.tum", pure=False)
            with pytest.raises(hiball.ParseError, match=r"^bad\.tum:1: expected 8 fields"):
                future.result(timeout=120)


def test_build_lab_refuses_a_negative_seed_with_value_error():
    with pytest.raises(ValueError, match=r"seed .*\[0, 2\^64\).*-1"):
        lab.build_lab(seed=-1)
    with pytest.raises(ValueError, match="seed"):
        lab.build_lab(seed=2**64)


def test_a_lab_reused_for_a_second_run_is_refused_naming_it():
    the_lab, _ = lab.build_lab(path="walk", duration_s=1.0, seed=1)
    lab.simulate(the_lab, duration_s=0.2)
    with pytest.raises(ValueError, match=r"^the_lab: this Lab has already run .*build a fresh one"):
        lab.simulate(the_lab, duration_s=0.2)


def test_filter_noise_errors_name_the_field(tmp_path):
    with pytest.raises(ValueError, match=r"position_noise_m2_per_s3 \(x axis\).*-1"):
        the_lab, _ = lab.build_lab(path="stationary", duration_s=0.5, seed=1)
        lab.simulate(the_lab, {"filter": {"position_noise_m2_per_s3": [-1.0, 1.0, 1.0]}}, duration_s=0.1)


def test_tune_refuses_workers_below_one_before_any_run():
    for bad in (0, -1, True):
        with pytest.raises(ValueError, match="workers"):
            tune.tune(["stationary"], 1.0, [1], workers=bad)


def test_tune_refuses_a_bad_path_before_any_run(tmp_path):
    bad = tmp_path / "bad.tum"
    bad.write_text("0 1 2 3 0 0 0\n")
    with pytest.raises(hiball.ParseError, match=r"bad\.tum:1:"):
        tune.tune(["stationary"], 1.0, [1], holdout=[str(bad)], workers=1)


def test_a_worse_holdout_warns_and_a_better_one_does_not():
    (w,) = tune.holdout_warnings(1.63, 2.80)
    assert "held-out metric got worse" in w and "1.6300 mm -> 2.8000 mm" in w
    assert tune.holdout_warnings(1.63, 1.20) == []
    assert tune.holdout_warnings(float("nan"), float("nan")) == []  # no held-out paths


def _cli(*args: str, cwd) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "hiball.cli", *args], cwd=cwd, capture_output=True, text=True, timeout=600)


def test_tune_in_a_log_has_no_carriage_returns_and_prints_its_warnings(tmp_path):
    r = _cli("tune", "--paths", "stationary", "--seeds", "1", "--duration", "1.5", "--holdout", "slow", "--holdout-duration", "1.5",
             "--max-evals", "1", "--workers", "1", "--out", "t.json", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "\r" not in r.stderr, "no progress-bar redraws when stderr is not a terminal"
    doc = json.loads((tmp_path / "t.json").read_text())
    assert doc["warnings"] == tune.holdout_warnings(doc["before"]["holdout"], doc["after"]["holdout"])
    for w in doc["warnings"]:
        assert f"hiball tune: warning: {w}" in r.stderr


def test_lab_json_is_one_line(tmp_path):
    r = _cli("lab", "--json", cwd=tmp_path)
    assert r.returncode == 0 and r.stdout.count("\n") == 1
    assert json.loads(r.stdout)["leds"] > 0


def test_a_still_run_says_why_the_led_error_did_not_change(tmp_path):
    r = _cli("simulate", "--path", "stationary", "--duration", "2", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    (row,) = [line for line in r.stdout.splitlines() if line.startswith("LED error (all measured")]
    assert "unchanged: autocalibration refines an LED only after seeing it from two places 10 cm apart" in row
    assert "RSS" not in r.stdout  # the run-length-dependent sum is left to --json
    moving = {"config": {"use_autocal": True, "autocal_min_baseline_m": 0.1}, "led_error_rms_mm_initial_all_measured": 5.27, "led_error_rms_mm_final_all_measured": 3.1}
    assert autocal_note(moving) == ""
    off = dict(moving, config={"use_autocal": False}, led_error_rms_mm_final_all_measured=5.27)
    assert autocal_note(off) == ""


def test_demo_tables_are_narrow_and_not_padded():
    long_note = "a note long enough to push the comparison table far past any terminal's width " * 2
    rows = [{"quantity": "noise, still", "paper": "0.2 mm", "ours": "0.19 mm", "note": long_note}, {"quantity": "lost lock", "paper": "none", "ours": "0", "note": "short"}]
    text = demo.render(rows)
    assert all(len(line) <= demo.TABLE_WIDTH for line in text.splitlines())
    assert all(line == line.rstrip() for line in text.splitlines())
    assert "noise, still [1]" in text and "[1] a note long enough" in text and "[2] short" in text
    assert demo.paths_phrase(1) == "over the one path" and demo.paths_phrase(4) == "over all 4 paths"
    per_path = {k: "1.00" for k in {c for g in demo.PER_PATH_GROUPS for c in g}}
    for keys in demo.PER_PATH_GROUPS:
        assert all(len(line) <= demo.TABLE_WIDTH for line in demo.render([per_path], keys=keys).splitlines())


def test_one_pose_path_error_names_the_file(tmp_path):
    one = tmp_path / "one.tum"
    one.write_text("0 1 1 1.5 0 0 0 1\n")
    with pytest.raises(ValueError, match=r"one\.tum: holds one pose"):
        lab.build_lab(path=str(one), duration_s=1.0)


def test_simulate_takes_a_layout_file(tmp_path):
    from pathlib import Path

    layout = Path(__file__).resolve().parents[1] / "crates" / "hiball-models" / "data" / "rectangle.toml"
    r = _cli("simulate", "--layout", str(layout), "--duration", "1", "--json", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    on_layout = json.loads(r.stdout)
    assert on_layout["config"]["layout"] == str(layout)
    built_in = json.loads(_cli("simulate", "--duration", "1", "--json", cwd=tmp_path).stdout)
    # Another ceiling: other LEDs seen, with other installation errors.
    assert (on_layout["leds_measured"], on_layout["led_error_rms_mm_initial_all_measured"]) != (
        built_in["leds_measured"], built_in["led_error_rms_mm_initial_all_measured"])
    r = _cli("lab", "--layout", str(layout), "--json", cwd=tmp_path)
    expected = json.loads(r.stdout)["leds"]
    default = json.loads(_cli("lab", "--json", cwd=tmp_path).stdout)["leds"]
    assert expected != default  # the layout really is another ceiling


def test_calibrate_in_a_log_has_no_carriage_returns(tmp_path):
    r = _cli("calibrate", "--out", "cam.json", "--repeats", "5", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "\r" not in r.stderr and (tmp_path / "cam.json").is_file()
