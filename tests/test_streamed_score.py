"""The streaming scorer (Rust, ``hiball::sim::score``, what ``hiball simulate`` uses) against the
array reference :func:`hiball.metrics.summarize` on the same run, and the TUM files ``--out``
writes as the run goes.

Tolerances, stated: figures computed the same way in both (sums, maxima, moments, the lock and
LED figures) agree to 1e-9 relative (float summation order and Welford's running moments against
numpy's two-pass ones); the noise high-pass, computed block-wise in the streaming scorer, to
1e-4 relative when the run is cut into several blocks (measured: 2.7e-5 with 4 s blocks on this
14 s walk; 1.2e-5 per axis and 1.3e-6 combined on a 60 s vigorous run with the default 30 s
blocks) and to 1e-9 when the run fits in one block."""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np
import pytest

from hiball import cli, lab, metrics
from hiball.commands import simulate as sim_cmd

#: Keys whose values are wall-clock times (differ between any two runs).
WALL = {"wall_seconds", "compute_us_per_update", "compute_us_per_estimate"}
#: The noise figures (the block-wise high-pass).
NOISE = {
    "noise_position_std_mm",
    "noise_orientation_std_deg",
    "noise_position_std_mm_per_axis",
    "noise_orientation_std_deg_per_axis",
    "noise_position_std_mm_truth_free",
    "noise_orientation_std_deg_truth_free",
}


def both(path: str, duration_s: float, seed: int, score: dict[str, Any] | None = None) -> tuple[dict[str, Any], dict[str, Any], Any]:
    """One run, scored by both: ``(reference summary, streamed summary, raw run)``."""
    the_lab, info = lab.build_lab(path=path, duration_s=duration_s, seed=seed)
    stationary = sim_cmd.is_stationary(info)
    opts = sim_cmd.score_options(stationary, metrics.DEFAULT_POINT_DISTANCE_M, 0, duration_s)
    opts.update(score or {})
    run = lab.simulate_streamed(the_lab, {"seed": seed}, score=opts, keep_log=True, duration_s=duration_s, seed=seed, camera="true-optics")
    ref = dict(metrics.summarize(run, the_lab, stationary, duration_s=duration_s))  # type: ignore[arg-type]
    ref.pop("series")
    streamed = sim_cmd.summary_from_score(run, the_lab, stationary, duration_s, metrics.DEFAULT_POINT_DISTANCE_M)
    return ref, streamed, run


def assert_agree(ref: dict[str, Any], got: dict[str, Any], noise_rel: float, rel: float = 1e-9) -> None:
    assert set(ref) == set(got), set(ref) ^ set(got)
    for k in ref:
        if k in WALL:
            continue
        a, b = ref[k], got[k]
        tol = noise_rel if k in NOISE else rel
        if isinstance(a, float) or (isinstance(a, list) and a and isinstance(a[0], float)):
            a_, b_ = np.atleast_1d(np.asarray(a, float)), np.atleast_1d(np.asarray(b, float))
            assert np.array_equal(np.isnan(a_), np.isnan(b_)), (k, a, b)
            ok = ~np.isnan(a_)
            assert np.allclose(a_[ok], b_[ok], rtol=tol, atol=0.0), (k, a, b)
        else:
            assert a == b, (k, a, b)


def test_walk_streamed_figures_agree_with_the_array_reference_across_blocks() -> None:
    ref, got, run = both("walk", 14.0, 2, {"block_s": 4.0})
    score = run["score"]
    assert score["highpass_blocks"] >= 2
    assert ref["noise_method"] == got["noise_method"] == "high-pass 2 Hz (reference: truth)"
    assert_agree(ref, got, noise_rel=1e-4)
    # the lock figures the JSON carries: the streaming scorer's against the log's (Rust)
    log_metrics = json.loads(lab._simulate(lab.build_lab(path="walk", duration_s=14.0, seed=2)[0], json.dumps({"seed": 2}), json.dumps({"duration_s": 14.0, "seed": 2, "camera": "true-optics"}))["run_metrics_json"])
    for k in ("acquisitions", "unlocked_intervals", "unlocked_at_end", "max_error_while_locked_mm"):
        assert run["run_metrics"][k] == log_metrics[k], k
    assert math.isclose(run["run_metrics"]["time_unlocked_s"], log_metrics["time_unlocked_s"], rel_tol=1e-12, abs_tol=1e-15)


def test_one_block_agrees_to_rounding_and_the_stationary_and_short_cases_too() -> None:
    ref, got, run = both("vigorous", 8.0, 1)
    assert run["score"]["highpass_blocks"] == 1
    assert_agree(ref, got, noise_rel=1e-9)
    ref, got, _ = both("stationary", 4.0, 1)
    assert got["noise_method"] == "standard deviation (stationary)"
    assert_agree(ref, got, noise_rel=1e-9)
    # 1.5 s: the windows shrink and the high-pass has too little to work on
    ref, got, _ = both("slow", 1.5, 1)
    assert got["settle_s"] < 1.0 and got["noise_method"].startswith("run too short")
    assert_agree(ref, got, noise_rel=1e-9)


def test_the_scorers_defaults_are_the_array_references() -> None:
    import inspect

    from hiball import _hiball

    d = json.loads(_hiball.score_options_default_json())
    sig = inspect.signature(metrics.summarize).parameters
    assert d["cutoff_hz"] == metrics.HIGHPASS_CUTOFF_HZ == sig["cutoff_hz"].default
    assert d["filter_order"] == metrics.FILTER_ORDER
    assert d["point_distance_m"] == metrics.DEFAULT_POINT_DISTANCE_M == sig["point_distance_m"].default
    assert d["settle_s"] == sig["settle_s"].default and d["edge_s"] == sig["edge_s"].default
    assert d["margin_s"] >= d["edge_s"]


def test_bins_partition_the_run() -> None:
    the_lab, _ = lab.build_lab(path="walk", duration_s=6.0, seed=1)
    opts = sim_cmd.score_options(False, 1.0, 3, 6.0)
    run = lab.simulate_streamed(the_lab, score=opts, duration_s=6.0, seed=1)
    assert "t_s" not in run  # no log unless asked for
    bins = run["score"]["bins"]
    assert [(b["from_s"], b["to_s"]) for b in bins] == [(0.0, 2.0), (2.0, 4.0), (4.0, 6.0)]
    assert sum(b["estimates"] for b in bins) == run["score"]["scored"]
    # the first bin holds the convergence second, left out
    assert bins[0]["estimates"] < bins[1]["estimates"]
    d2 = sum(b["estimates"] * b["error_metric_rms_m"] ** 2 for b in bins)
    assert math.isclose(math.sqrt(d2 / run["score"]["scored"]), run["score"]["error_metric"]["rms_m"], rel_tol=1e-9)


def test_cli_out_streams_the_same_trajectories_as_the_log(capsys: pytest.CaptureFixture[str], tmp_path: Any) -> None:
    out = tmp_path / "run"
    assert cli.main(["simulate", "--path", "walk", "--duration", "2", "--out", str(out), "--json", "--bins", "2"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert len(s["error_by_bin"]) == 2
    assert sorted(p.name for p in out.iterdir()) == ["estimate.tum", "leds.json", "manifest.json", "truth.tum"]  # no temporary left
    # the log's arrays, written the array way, for the same run
    _, run, _ = sim_cmd.run_path("walk", 2.0, 1)
    ref = tmp_path / "ref"
    sim_cmd.write_outputs(str(ref), run)
    for name in ("estimate.tum", "truth.tum"):
        # byte for byte: the header, the identity, every row (shortest round-trip digits)
        assert (out / name).read_bytes() == (ref / name).read_bytes(), name
    assert (out / "leds.json").read_text() == (ref / "leds.json").read_text()
    assert s["files"]["estimate"] == str(out / "estimate.tum")


def test_a_failed_streamed_run_leaves_nothing_under_the_final_names(tmp_path: Any) -> None:
    (tmp_path / "estimate.tum").write_text("old\n")
    the_lab, _ = lab.build_lab(path="slow", duration_s=1.0, seed=1)
    with pytest.raises(ValueError, match="TUM header"):
        lab.simulate_streamed(the_lab, duration_s=1.0, tum_dir=tmp_path, tum_header="not a comment\n")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["estimate.tum"]
    assert (tmp_path / "estimate.tum").read_text() == "old\n"
