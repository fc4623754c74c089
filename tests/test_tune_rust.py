"""The tuner's scoring in Rust (hiball.tune.LocalRuns, hiball._hiball.TuneRuns): the streamed
§6.2.2 metric is the one computed in Python from a run's whole log (hiball.tune.run_metric),
threads change nothing, and the runs are the same at every evaluation."""

from __future__ import annotations

import json

import pytest

from hiball import _hiball, lab, tune

FIELDS = ("rms", "peak", "position_rmse_mm", "orientation_rmse_deg")


@pytest.mark.parametrize(("path", "duration_s", "seed"), [("walk", 3.0, 4), ("vigorous", 5.0, 2)])
def test_the_rust_run_metric_is_the_python_one(path, duration_s, seed):
    # 3 s: the settle window is a quarter of the span (under 4 s), known only at the end; 5 s: 1 s.
    frag = tune.tracker_fragment(tune.default_vector())
    _, (got,) = tune.LocalRuns([path], duration_s, [seed]).evaluate(frag)
    want = tune.run_metric(path, duration_s, seed, frag)
    assert got["path"] == path and got["seed"] == seed and "error" not in got
    for k in FIELDS:
        assert got[k] == pytest.approx(want[k], rel=1e-9, abs=0), k
        assert 0 < got[k] < 50, (k, got[k])
    assert got["lost_lock"] == want["lost_lock"]


def test_a_refused_configuration_fails_the_run_in_both():
    frag = {"filter": {"position_noise_m2_per_s3": [-1.0, 1.0, 1.0]}}
    _, (got,) = tune.LocalRuns(["stationary"], 1.0, [1]).evaluate(frag)
    want = tune.run_metric("stationary", 1.0, 1, frag)
    assert got["rms"] == want["rms"] == tune.FAILED_RUN_MM
    assert "position_noise_m2_per_s3" in got["error"] and "position_noise_m2_per_s3" in want["error"]


def test_threads_change_nothing_and_every_evaluation_runs_the_same_runs():
    frag = tune.tracker_fragment(tune.default_vector())
    one = tune.LocalRuns(["walk", "slow"], 1.5, [1, 2], workers=1)
    two = tune.LocalRuns(["walk", "slow"], 1.5, [1, 2], workers=2)
    assert (one.workers, two.workers, len(two.runs)) == (1, 2, 4)
    a, runs_a = one.evaluate(frag)
    b, runs_b = two.evaluate(frag)
    c, _ = two.evaluate(frag)
    assert a == b == c
    assert [(r["path"], r["seed"]) for r in runs_b] == [("walk", 1), ("walk", 2), ("slow", 1), ("slow", 2)]
    assert [r["rms"] for r in runs_a] == [r["rms"] for r in runs_b]
    assert len({r["rms"] for r in runs_b}) == 4  # four different runs
    stiff = tune.default_vector()
    stiff[:3] = -5.0
    assert two.evaluate(tune.tracker_fragment(stiff))[0] != a


def test_tune_runs_refuse_bad_input_by_name():
    the_lab, _ = lab.build_lab(path="stationary", duration_s=1.0, seed=1)
    opts = json.dumps({"duration_s": 1.0, "seed": 1})
    with pytest.raises(ValueError, match="one of each per run"):
        _hiball.TuneRuns([the_lab], [opts, opts], [1])
    with pytest.raises(ValueError, match="workers"):
        _hiball.TuneRuns([the_lab], [opts], [1], 0)
    with pytest.raises(ValueError, match="run options of run 0.*no_such"):
        _hiball.TuneRuns([the_lab], [json.dumps({"no_such": 1})], [1])
    runs = _hiball.TuneRuns([the_lab], [opts], [1], 1)
    with pytest.raises(ValueError, match="tracker config.*no_such"):
        runs.score(json.dumps({"no_such": 1}))
    lab.simulate(the_lab, duration_s=0.2)
    with pytest.raises(ValueError, match="already run"):
        _hiball.TuneRuns([the_lab], [opts], [1])
