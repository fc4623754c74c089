"""The Python API of the simulated lab: building labs, whole runs, the notebook tracker."""

import numpy as np
import pytest

from hiball import lab


def test_three_balls_share_one_ceiling():
    the_lab, info = lab.build_lab(["walk", "slow", "stationary"], duration_s=3.0, seed=2)
    assert the_lab.num_balls == 3 and len(info["balls"]) == 3
    run = lab.simulate(the_lab, duration_s=3.0)
    counts = np.bincount(run["ball"], minlength=3)
    assert counts.max() - counts.min() <= 1
    err = np.linalg.norm(run["position_m"] - run["true_position_m"], axis=1)
    for b in range(3):
        assert np.sqrt((err[(run["ball"] == b) & (run["t_s"] > 1)] ** 2).mean()) < 5e-3
    assert run["stats"]["lost_lock"] == 0


def test_too_many_balls_is_a_clear_error():
    with pytest.raises(ValueError, match="1 to 4 HiBalls"):
        lab.build_lab(["slow"] * 5, duration_s=1.0)


def test_notebook_tracker_steps_one_measurement_at_a_time(tmp_path):
    the_lab, _ = lab.build_lab("slow", duration_s=2.0, seed=3)
    t = lab.Tracker(the_lab)
    times = []
    for _ in range(500):
        e = t.step()
        times.append(e["t_s"])
        assert e["kind"] in ("updated", "not_seen", "saturated", "no_candidate") or e["kind"].startswith("rejected:")
        # Every report says whether it is locked, and if not, why.
        assert (e["lock_loss"] is None) == e["locked"]
        assert e["lock_loss"] in (None, "not_acquired", "coasting", "uncertain", "geometry", "innovations", "misses", "recovering", "degraded", "no_led_in_view")
        # ... and which of the five states it is in.
        assert e["state"] in ("fresh", "locked", "degraded", "lost", "not-tracked")
        assert (e["state"] == "locked") == e["locked"]
        # ... and how well the LEDs read in the last 20 ms pin the position by themselves.
        assert e["geometry_position_std_m"] >= 0.0
    assert np.all(np.diff(times) > 0)
    assert t.stats()["measurements"] == 500
    assert t.stats()["acquisitions"] == 1, "the notebook tracker starts from nothing, as every run does"
    pos, quat = t.pose()
    true_pos, _ = the_lab.true_pose(times[-1])
    assert np.linalg.norm(np.array(pos) - np.array(true_pos)) < 0.01
    db = tmp_path / "leds.json"
    t.save_led_database(db)
    t2 = lab.Tracker(the_lab)
    t2.load_led_database(db)
    np.testing.assert_array_equal(t.led_estimates()[0], t2.led_estimates()[0])
    db.write_text(db.read_text()[:-20])
    with pytest.raises(ValueError):
        t2.load_led_database(db)


def test_unknown_config_key_names_itself():
    with pytest.raises(ValueError, match="unknown tracker config key 'bogus'"):
        lab.tracker_config(bogus=1)
    the_lab, _ = lab.build_lab("stationary", duration_s=1.0)
    with pytest.raises(ValueError, match="filter"):
        lab.simulate(the_lab, tracker={"filter": {"no_such_field": 1}}, duration_s=0.5)


# --- recorded paths placed honestly: the up axis is the user's, never guessed from the name ---

from shared_paths import SHARED as _SHARED  # noqa: E402

_BVH = _SHARED / "motion" / "bvh_cmu_01_01_head.tum"  # y up (its provenance README says so)


def test_up_axis_is_given_not_guessed_from_the_file_name(tmp_path):
    import shutil

    renamed = tmp_path / "head.tum"  # no "bvh" in the name
    shutil.copy(_BVH, renamed)
    _, by_name = lab.build_lab(str(_BVH), duration_s=5.0, seed=1)
    _, renamed_info = lab.build_lab(str(renamed), duration_s=5.0, seed=1)
    assert by_name["up_axis"] == renamed_info["up_axis"] == "+z"  # the default, whatever the name
    assert by_name["mean_tilt_deg"] == renamed_info["mean_tilt_deg"]
    _, right = lab.build_lab(str(_BVH), duration_s=5.0, seed=1, up_axis="+y")
    assert right["up_axis"] == "+y" and right["warnings"] == []
    assert right["mean_tilt_deg"] < 20.0 < 60.0 < by_name["mean_tilt_deg"]


def test_a_wrongly_placed_file_gets_a_warning_naming_it():
    _, info = lab.build_lab(str(_BVH), duration_s=5.0, seed=1, up_axis="+z")
    assert len(info["warnings"]) == 1
    w = info["warnings"][0]
    assert str(_BVH) in w and "--up-axis" in w and "from vertical" in w
    assert 0.0 <= info["fraction_under_ceiling"] <= 1.0


def test_placement_check_counts_time_outside_the_footprint():
    from hiball import motion

    ceiling = lab.Ceiling.unc_default()
    lo, hi = ceiling.bounds_xy()
    t = np.linspace(0.0, 1.0, 101)
    inside = [(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, 1.7]
    pos = np.array([inside] * 90 + [[hi[0] + 2.0, hi[1] + 2.0, 1.7]] * 11)  # 11 of 101 samples 2 m out
    quat = np.tile([0.0, 0.0, 0.0, 1.0], (101, 1))
    check = lab.placement_check(motion.Trajectory(t, pos, quat), ceiling)
    assert check["fraction_under_ceiling"] == pytest.approx(90 / 101)
    assert check["mean_tilt_deg"] == pytest.approx(0.0, abs=1e-9)
    assert len(check["warnings"]) == 1 and "outside the ceiling's footprint for 11 %" in check["warnings"][0]
    # Lying on its side: 90 degrees from vertical.
    side = np.tile([np.sin(np.pi / 4), 0.0, 0.0, np.cos(np.pi / 4)], (101, 1))
    check = lab.placement_check(motion.Trajectory(t, np.array([inside] * 101), side), ceiling)
    assert check["mean_tilt_deg"] == pytest.approx(90.0) and check["fraction_under_ceiling"] == 1.0
    assert len(check["warnings"]) == 1 and "90 deg from vertical" in check["warnings"][0]


def test_bad_up_axis_is_refused():
    with pytest.raises(ValueError, match="up_axis must be one of"):
        lab.build_lab(str(_BVH), duration_s=1.0, up_axis="y-up")
    with pytest.raises(ValueError, match="2 axes for 1 paths"):
        lab.build_lab(str(_BVH), duration_s=1.0, up_axis=["+y", "+z"])


def test_notebook_tracker_takes_the_privileged_start_only_when_asked():
    the_lab, _ = lab.build_lab("stationary", duration_s=1.0, seed=2)
    t = lab.Tracker(the_lab, start_from_truth=True)
    first = t.step()
    assert first["state"] == "fresh" and not first["locked"], "a given start pose is confirmed before it is locked"
    for _ in range(200):
        t.step()
    assert t.stats()["acquisitions"] == 0


def test_a_lab_streams_built_in_paths_and_runs_as_on_the_path_held_in_memory():
    """build_lab streams a built-in path (the lab holds two chunks of it, whatever the
    duration); the same path held in memory as a Trajectory gives the same run, bit for bit."""
    from hiball import ceiling as hc, motion
    from hiball._hiball import Lab

    streamed, info = lab.build_lab(path="vigorous", duration_s=12.0, seed=4)
    unc = hc.Ceiling.unc_default()
    held, info2 = lab.make_path("vigorous", 12.0, 4, unc)
    assert isinstance(held, motion.Trajectory) and len(held) == 12_001
    assert info["stats"] == info2["stats"] and info["fraction_under_ceiling"] == info2["fraction_under_ceiling"]
    in_memory = Lab(unc, [held], streamed.config_json())
    a = lab.simulate(streamed, duration_s=12.0, start_from_truth=True)
    b = lab.simulate(in_memory, duration_s=12.0, start_from_truth=True)
    for key in ("t_s", "position_m", "quat_xyzw", "true_position_m"):
        assert np.array_equal(a[key], b[key]), key
    with pytest.raises(TypeError, match=r"paths\[0\]: a Trajectory or a GeneratedPath"):
        Lab(unc, ["walk"])


def test_long_built_in_paths_are_streamed_with_their_statistics_over_pieces():
    """A path longer than a Trajectory may hold (an hour) is streamed; its statistics come
    from pieces of a minute, and match the whole path's where both exist."""
    from hiball import ceiling as hc

    unc = hc.Ceiling.unc_default()
    with pytest.raises(ValueError, match="a lab streams it"):
        lab.make_path("walk", 3601.0, 1, unc)
    gen, info = lab._builtin_path("walk", 150.0, 2, unc)
    whole = lab.motion.motion_stats(gen.slice(0, len(gen)))
    st = info["stats"]
    assert st["duration_s"] == whole["duration_s"] == 150.0
    for key in ("speed_rms_m_s", "turn_rate_rms_deg_s", "speed_max_m_s", "height_min_m", "height_max_m"):
        assert abs(st[key] - whole[key]) <= 1e-3 * abs(whole[key]), (key, st[key], whole[key])
    assert info["fraction_under_ceiling"] == lab.placement_check(gen.slice(0, len(gen)), unc)["fraction_under_ceiling"]
