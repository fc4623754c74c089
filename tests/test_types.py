"""The result types in ``hiball.types`` say what the results really hold: each result is checked
at run time against its TypedDict, key by key (no key missing, none extra) and value by value
(numbers, strings, lists, nested dicts, and numpy arrays with their dtype). A key the binding adds
or drops, or an array whose dtype changes, fails here, naming the key."""

import json
import types
import typing
from typing import Any, Literal, NotRequired, Union, get_args, get_origin

import numpy as np
import pytest

from hiball import _hiball, ball, cli, lab, motion, record, sensor, tune
from hiball import types as T


def check(value: Any, tp: Any, where: str = "result") -> None:
    """Raise AssertionError naming the first place where ``value`` does not fit ``tp``."""
    origin = get_origin(tp)
    if tp is Any:
        return
    if tp is None or tp is type(None):
        assert value is None, f"{where}: expected None, got {value!r}"
        return
    if origin in (Union, types.UnionType):
        errors = []
        for arm in get_args(tp):
            try:
                check(value, arm, where)
                return
            except AssertionError as e:
                errors.append(str(e))
        raise AssertionError(f"{where}: {value!r:.80} fits none of {tp}: {errors}")
    if origin is Literal:
        assert value in get_args(tp), f"{where}: {value!r} is not one of {get_args(tp)}"
        return
    if origin is np.ndarray:
        assert isinstance(value, np.ndarray), f"{where}: expected a numpy array, got {type(value).__name__}"
        want = get_args(get_args(tp)[1])[0]
        assert value.dtype == np.dtype(want), f"{where}: dtype {value.dtype}, the type says {np.dtype(want)}"
        return
    if typing.is_typeddict(tp):
        assert isinstance(value, dict), f"{where}: expected a dict ({tp.__name__}), got {type(value).__name__}"
        hints = typing.get_type_hints(tp)
        missing = tp.__required_keys__ - value.keys()
        extra = value.keys() - hints.keys()
        assert not missing, f"{where}: keys {sorted(missing)} of {tp.__name__} are missing"
        assert not extra, f"{where}: keys {sorted(extra)} are not in {tp.__name__}"
        for k, v in value.items():
            check(v, hints[k], f"{where}[{k!r}]")
        return
    if origin is list:
        assert isinstance(value, list), f"{where}: expected a list, got {type(value).__name__}"
        (item,) = get_args(tp)
        for i, v in enumerate(value):
            check(v, item, f"{where}[{i}]")
        return
    if origin is tuple:
        assert isinstance(value, tuple), f"{where}: expected a tuple, got {type(value).__name__}"
        args = get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            args = (args[0],) * len(value)
        assert len(value) == len(args), f"{where}: {len(value)} entries, the type says {len(args)}"
        for i, (v, a) in enumerate(zip(value, args)):
            check(v, a, f"{where}[{i}]")
        return
    if origin is dict:
        assert isinstance(value, dict), f"{where}: expected a dict, got {type(value).__name__}"
        kt, vt = get_args(tp)
        for k, v in value.items():
            check(k, kt, f"{where} key")
            check(v, vt, f"{where}[{k!r}]")
        return
    if tp is float:
        assert isinstance(value, (int, float)) and not isinstance(value, bool), f"{where}: expected a float, got {value!r}"
        return
    if tp is int:
        assert isinstance(value, int) and not isinstance(value, bool), f"{where}: expected an int, got {value!r}"
        return
    assert isinstance(value, tp), f"{where}: expected {tp}, got {type(value).__name__}"


def test_the_checker_fails_on_a_missing_key_an_extra_key_and_a_wrong_dtype():
    good = {"id": 0, "lens": 0, "lepd": 0, "primary": True}
    check(good, T.ViewInfo)
    with pytest.raises(AssertionError, match="keys \\['primary'\\] of ViewInfo are missing"):
        check({k: v for k, v in good.items() if k != "primary"}, T.ViewInfo)
    with pytest.raises(AssertionError, match="keys \\['colour'\\] are not in ViewInfo"):
        check(dict(good, colour="red"), T.ViewInfo)
    with pytest.raises(AssertionError, match="dtype float32, the type says float64"):
        check(np.zeros(3, np.float32), T.F64Array)


@pytest.fixture(scope="module")
def run():
    the_lab, _ = lab.build_lab(path="walk", duration_s=1.0, seed=1)
    return lab.simulate(the_lab, duration_s=1.0)


def test_a_simulation_run(run):
    check(run, T.SimulationRun, "lab.simulate(...)")


def test_the_metrics_of_a_run(run):
    from hiball import metrics

    the_lab, _ = lab.build_lab(path="walk", duration_s=1.0, seed=1)
    fresh = lab.simulate(the_lab, duration_s=1.0)
    summary = dict(metrics.summarize(fresh, the_lab, False))
    dynamic = [k for k in summary if k.startswith("leds_measured_")]
    assert dynamic == [f"leds_measured_{metrics.MIN_LED_UPDATES}"], "the one key RunSummary documents but cannot name"
    del summary[dynamic[0]]
    check(summary, T.RunSummary, "metrics.summarize(...)")
    p, q = run["position_m"], run["quat_xyzw"]
    check(metrics.error_metric(p, q, run["true_position_m"], run["true_quat_xyzw"]), T.ErrorMetric, "metrics.error_metric(...)")


def test_a_scenario_run():
    check(lab.run_scenario("outliers", seed=1), T.ScenarioRun, "lab.run_scenario('outliers')")


def test_the_notebook_tracker_and_acquisition():
    the_lab, _ = lab.build_lab(path="stationary", duration_s=1.0, seed=2)
    t = lab.Tracker(the_lab)
    for _ in range(50):
        est = t.step()
    check(est, T.StepEstimate, "Tracker.step()")
    check(t.stats(), T.TrackerStats, "Tracker.stats()")
    fresh, _ = lab.build_lab(path="stationary", duration_s=2.0, seed=3)
    got = lab.acquire(fresh)
    assert got["locked"], "acquisition of a still ball under the ceiling locks (so every key is checked)"
    check(got, T.AcquireResult, "lab.acquire(...)")


def test_measurements_and_the_ball():
    the_lab, _ = lab.build_lab(path="stationary", duration_s=1.0, seed=1)
    check(the_lab.measure(0, 0, 0.5, 4), T.Measurement, "Lab.measure(...)")
    batch = the_lab.measure_many(np.array([0, 1]), np.array([5, 6]), np.array([0.5, 0.5]), np.array([4, 4]))
    check(batch, T.MeasurementBatch, "Lab.measure_many(...)")
    check(ball.HiBall.design().views, list[T.ViewInfo], "HiBall.views")


def test_motion_reports():
    t = np.arange(0.0, 2.0, 0.01)
    t = np.delete(t, range(50, 90))  # a 0.4 s drop-out: split
    pos = np.stack([0.1 * t, 0.0 * t, 1.6 + 0.0 * t], axis=1)
    quat = np.tile([0.0, 0.0, 0.0, 1.0], (len(t), 1))
    traj = motion.Trajectory(t, pos, quat)
    smooth, gaps = _hiball.preprocess_with_report(traj)
    check(gaps, T.GapReport, "preprocess_with_report(...)[1]")
    placed, placement = _hiball.place_in_lab(smooth, ceiling_height_m=2.95)
    check(placement, T.Placement, "place_in_lab(...)[1]")
    check(_hiball.motion_stats(placed), T.MotionStats, "motion_stats(...)")


def test_sensor_results():
    raw = sensor.simulate_readings(None, [[0.0, 0.0], [1e-3, 0.0]], [1e-6, 1e-6])
    check(raw, T.RawReadings, "sensor.simulate_readings(...)")
    check(sensor.noise_budget(None, (0.0, 0.0), 1e-6), T.NoiseBudget, "sensor.noise_budget(...)")


def test_a_tuning_run():
    check(tune.run_metric("walk", 1.0, 1, {}), T.TuneRun, "tune.run_metric(...)")


def test_a_recording_and_its_replay(tmp_path, capsys):
    path = tmp_path / "s.mcap"
    assert cli.main(["serve", "--path", "walk", "--duration", "0.3", "--vrpn-port", "0", "--record", str(path), "--json"]) == 0
    json.loads(capsys.readouterr().out)
    rec = record.read(path)
    check(rec, T.Recording, "record.read(...)")
    check(_hiball.read_recording(str(path)), T.RecordingRaw, "read_recording(...)")
    check(record.replay(path), T.ReplayReport, "record.replay(...)")
    served = _hiball.run_device(f"replay:{path}", run_options_json=json.dumps({"duration_s": 0.3}), real_time=False, keep_estimates=True)
    assert "estimates" in served and "replay" in served, "every optional key is present, so every key is checked"
    check(served, T.DeviceRunSummary, "run_device('replay:...')")
