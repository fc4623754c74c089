"""Tests of hiball.motion: TUM files, preprocessing, drop-outs, placement, generated paths."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import hiball
from hiball import motion

from shared_paths import SHARED as _SHARED_ROOT

SHARED = _SHARED_ROOT / "motion"
LAB = dict(centre_xy=(3.0, 4.0), floor_min_xy=(0.5, 0.0), floor_max_xy=(5.5, 8.0), ceiling_height_m=2.9)


def shared(name: str) -> Path:
    p = SHARED / name
    if not p.is_file():
        pytest.skip(f"{p} absent")
    return p


# --- TUM files ---------------------------------------------------------------------------------


@st.composite
def trajectories(draw):
    n = draw(st.integers(1, 30))
    t0 = draw(st.floats(-1e9, 2e9))
    steps = draw(st.lists(st.floats(1e-3, 10.0), min_size=n, max_size=n))
    t = t0 + np.cumsum(steps)
    finite = st.floats(-1e4, 1e4, allow_nan=False, allow_infinity=False)
    pos = np.array(draw(st.lists(st.tuples(finite, finite, finite), min_size=n, max_size=n)), dtype=float)
    comp = st.floats(-1.0, 1.0)
    quats = draw(
        st.lists(
            st.tuples(comp, comp, comp, comp).filter(lambda q: sum(c * c for c in q) > 0.01),
            min_size=n,
            max_size=n,
        )
    )
    q = np.array(quats, dtype=float)
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    if np.any(np.diff(t) <= 0):  # float rounding at large t0 can collapse tiny steps
        t = t0 + np.arange(1, n + 1, dtype=float) * 16.0
    return motion.Trajectory(t, pos.reshape(n, 3), q)


@settings(max_examples=60, deadline=None)
@given(trajectories())
def test_tum_round_trip_is_exact(tmp_path_factory, traj):
    path = tmp_path_factory.mktemp("tum") / "path.tum"
    motion.write_tum(path, traj)
    back = motion.read_tum(path)
    assert np.array_equal(back.t, traj.t)
    assert np.array_equal(back.pos, traj.pos)
    qa, qb = back.quat_xyzw, traj.quat_xyzw
    same = np.all(qa == qb, axis=1) | np.all(qa == -qb, axis=1)  # q and -q: the same rotation
    assert same.all()
    # written quaternion signs are continuous
    assert np.all(np.sum(qa[1:] * qa[:-1], axis=1) >= 0)


@pytest.mark.parametrize(
    "text, line, words",
    [
        ("# header\n0 0 0 0 0 0 0 1\n1 2 3\n", 3, "8 fields"),
        ("0 0 0 0 0 0 0 1\n1 0 0 zero 0 0 0 1\n", 2, "not a number"),
        ("0 0 0 nan 0 0 0 1\n", 1, "not finite"),
        ("\n\n0 0 0 0 0 0 0.5 0.5\n", 3, "norm"),
        ("2 0 0 0 0 0 0 1\n1 0 0 0 0 0 0 1\n", 2, "earlier"),
    ],
)
def test_malformed_tum_names_file_and_line(tmp_path, text, line, words):
    path = tmp_path / "bad.tum"
    path.write_text(text)
    with pytest.raises(hiball.ParseError) as info:
        motion.read_tum(path)
    msg = str(info.value)
    assert isinstance(info.value, ValueError)
    assert msg.startswith(f"{path}:{line}:"), msg
    assert words in msg, msg


def test_missing_tum_is_oserror(tmp_path):
    with pytest.raises(OSError):
        motion.read_tum(tmp_path / "absent.tum")


def test_duplicate_timestamps_are_refused_with_file_and_line():
    with pytest.raises(hiball.ParseError, match=r"^dup\.tum:2: .*repeats the timestamp of line 1"):
        motion.parse_tum("0 0 0 0 0 0 0 1\n0 5 5 5 0 0 0 1\n1 1 0 0 0 0 0 1\n", "dup.tum")


def test_one_pose_file_is_refused_naming_the_file(tmp_path):
    one = tmp_path / "one.tum"
    one.write_text("0 1 1 1.5 0 0 0 1\n")
    with pytest.raises(ValueError, match=r"one\.tum: .*one pose"):
        motion.load_recorded_path(str(one), centre_xy=(3.0, 4.0))


def test_trajectory_checks_its_arrays():
    with pytest.raises(hiball.InvalidInputError, match="increase"):
        motion.Trajectory([0.0, 0.0], np.zeros((2, 3)), [[0, 0, 0, 1], [0, 0, 0, 1]])
    with pytest.raises(ValueError, match="shape"):
        motion.Trajectory([0.0, 1.0], np.zeros((2, 2)), [[0, 0, 0, 1], [0, 0, 0, 1]])
    with pytest.raises(ValueError, match="norm"):
        motion.Trajectory([0.0], np.zeros((1, 3)), [[0, 0, 0, 2]])


def test_pose_at_interpolates_and_clamps():
    yaw = math.radians(90)
    traj = motion.Trajectory(
        [0.0, 2.0], [[0, 0, 0], [2, 4, 6]], [[0, 0, 0, 1], [0, 0, math.sin(yaw / 2), math.cos(yaw / 2)]]
    )
    pos, quat = traj.pose_at([-1.0, 1.0, 5.0])
    assert np.allclose(pos, [[0, 0, 0], [1, 2, 3], [2, 4, 6]])
    assert np.allclose(quat[1], [0, 0, math.sin(yaw / 4), math.cos(yaw / 4)])
    p1, _ = traj.pose_at(0.5)
    assert p1.shape == (1, 3) and np.allclose(p1, [[0.5, 1.0, 1.5]])


# --- preprocessing -----------------------------------------------------------------------------


def test_filter_frequency_response():
    t = np.arange(20000) / 1000.0
    mid = slice(4000, 16000)
    for f_hz, check in [(0.5, "pass"), (10.0, "stop")]:
        x = np.sin(2 * np.pi * f_hz * t)
        y = motion.filtfilt(x, cutoff_hz=2.0, rate_hz=1000.0)
        basis = np.stack([np.sin(2 * np.pi * f_hz * t[mid]), np.cos(2 * np.pi * f_hz * t[mid])], axis=1)
        (a, b), *_ = np.linalg.lstsq(basis, y[mid], rcond=None)
        amp, phase = math.hypot(a, b), math.atan2(b, a)
        if check == "pass":
            assert 0.99 < amp < 1.0 + 1e-6
            assert abs(phase) < 1e-4  # zero phase
        else:
            assert 20 * math.log10(amp) < -40.0


def test_preprocess_70hz_to_1khz():
    t = 50.0 + np.arange(701) / 70.0
    buzz = 0.001 * np.sin(2 * np.pi * 15.0 * t)  # 1 mm at 15 Hz, far above the 2 Hz cut-off
    pos = np.stack([np.sin(0.5 * t), np.cos(0.3 * t), 1.7 + buzz], axis=1)
    yaw = 0.8 * t
    quat = np.stack([0 * t, 0 * t, np.sin(yaw / 2), np.cos(yaw / 2)], axis=1)
    out = motion.preprocess(motion.Trajectory(t, pos, quat))
    assert len(out) == 10001 and out.t[0] == 0.0 and abs(out.t[-1] - 10.0) < 1e-9
    assert np.allclose(np.diff(out.t), 1e-3)
    # the 15 Hz buzz is gone, the slow motion is kept
    truth = np.sin(0.5 * (out.t + 50.0))
    assert np.max(np.abs(out.pos[:, 0] - truth)) < 2e-3
    assert np.max(np.abs(out.pos[1000:-1000, 2] - 1.7)) < 1e-5
    assert np.allclose(np.linalg.norm(out.quat_xyzw, axis=1), 1.0)


def test_bad_preprocess_options():
    traj = motion.Trajectory([0.0, 1.0], np.zeros((2, 3)), [[0, 0, 0, 1]] * 2)
    with pytest.raises(hiball.InvalidInputError, match="cutoff_hz"):
        motion.preprocess(traj, cutoff_hz=600.0)
    with pytest.raises(ValueError, match="keep"):
        motion.handle_gaps(traj, keep="some")


# --- capture drop-outs on the real recordings ---------------------------------------------------


def test_drop_outs_fr1_xyz():
    report = motion.detect_gaps(motion.read_tum(shared("tum_fr1_xyz.tum")))
    assert len(report["gaps"]) == 1
    gap = report["gaps"][0]
    assert abs(gap["duration_s"] - 0.11) < 0.005 and gap["action"] == "bridged"


def test_drop_outs_fr2_desk_split_and_bridge():
    traj = motion.read_tum(shared("tum_fr2_desk.tum"))
    segments, report = motion.handle_gaps(traj, keep="all")
    assert len(report["gaps"]) == 55
    assert abs(report["longest_gap_s"] - 12.0) < 0.05
    # every gap up to 0.25 s bridged, every longer one split
    for g in report["gaps"]:
        assert g["action"] == ("bridged" if g["duration_s"] <= 0.25 else "split")
    assert report["split"] == 10 and report["bridged"] == 45
    assert len(segments) == 11 == len(report["segments"])
    assert sum(len(s) for s in segments) == len(traj) + report["samples_inserted"]
    longest, rep1 = motion.handle_gaps(traj)
    assert len(longest) == 1
    a, b = rep1["segments"][rep1["kept_segment"]]
    assert longest[0].t[0] == a and longest[0].t[-1] == b
    assert max(s.duration_s for s in segments) == pytest.approx(longest[0].duration_s)
    assert "split into 11 segments" in rep1["summary"]


@pytest.mark.parametrize("name, longest", [("tumvi_room1.tum", 1.1), ("tumvi_room2.tum", 2.5)])
def test_drop_outs_tumvi(name, longest):
    report = motion.detect_gaps(motion.read_tum(shared(name)))
    assert abs(report["longest_gap_s"] - longest) < 0.05


def test_load_recorded_bvh_y_up():
    path, info = motion.load_recorded_path(
        str(shared("bvh_cmu_01_01_head.tum")), centre_xy=(3.0, 4.0), up_axis="+y", head_height_m=1.7,
        ceiling_height_m=2.9,
    )
    assert info["gaps"]["gaps"] == []
    assert np.allclose(path.pos[:, :2].mean(axis=0), [3.0, 4.0])
    assert abs(path.pos[:, 2].mean() - 1.7) < 1e-9
    assert path.pos[:, 2].max() <= 2.9 - 0.5 + 1e-9
    assert info["placement"]["mean_tilt_deg"] < 30.0
    # the recorded height variation (its y, about 1.24–1.81 m) became z variation
    assert 0.4 < path.pos[:, 2].max() - path.pos[:, 2].min() < 0.7
    assert info["stats"]["rate_hz"] == pytest.approx(1000.0)


def test_place_in_lab_rejects_bad_options():
    traj = motion.Trajectory([0.0, 1.0], np.zeros((2, 3)), [[0, 0, 0, 1]] * 2)
    with pytest.raises(ValueError, match="up axis"):
        motion.place_in_lab(traj, up_axis="north")
    with pytest.raises(ValueError, match="mounting"):
        motion.place_in_lab(traj, mounting=[0, 0, 1])
    out, pl = motion.place_in_lab(traj, mounting=[0, 0, 0, 1], centre_xy=(1.0, 2.0))
    assert pl["body_from_ball_xyzw"] == [0.0, 0.0, 0.0, 1.0]
    assert np.allclose(out.pos[:, :2], [[1.0, 2.0]] * 2)


# --- built-in paths ----------------------------------------------------------------------------


def test_generated_paths_deterministic_and_named():
    assert list(motion.GENERATED_PATH_NAMES) == ["stationary", "slow", "walk", "vigorous"]
    a = motion.generated_path("vigorous", 3.0, 5, **LAB)
    b = motion.generated_path("vigorous", 3.0, 5, **LAB)
    assert np.array_equal(a.pos, b.pos) and np.array_equal(a.quat_xyzw, b.quat_xyzw)
    assert len(a) == 3001 and np.allclose(np.diff(a.t), 1e-3)
    with pytest.raises(ValueError, match="stationary, slow, walk, vigorous"):
        motion.generated_path("jog", 1.0, 0, **LAB)


def test_generated_statistics_comparable_to_real_paths():
    stats = {name: motion.motion_stats(motion.generated_path(name, 90.0, 11, **LAB)) for name in motion.GENERATED_PATH_NAMES}
    assert stats["stationary"]["speed_max_m_s"] < 1e-9
    # slow ~ TUM fr1/fr2 (README: speed RMS 0.33 / 0.22 m/s)
    assert 0.2 <= stats["slow"]["speed_rms_m_s"] <= 0.35
    assert 0.85 <= stats["walk"]["speed_rms_m_s"] <= 1.2
    # vigorous ~ TUM-VI / CMU (speed RMS 0.98–1.14 m/s, turn-rate peaks 221–310 deg/s)
    assert 0.85 <= stats["vigorous"]["speed_rms_m_s"] <= 1.3
    assert stats["vigorous"]["turn_rate_max_deg_s"] > 200.0
    assert stats["vigorous"]["height_min_m"] < 0.95


@pytest.mark.parametrize(
    "name, speed_rms, turn_rms",
    [("tum_fr1_xyz.tum", 0.33, 18), ("tum_fr2_desk.tum", 0.22, 12), ("tumvi_room1.tum", 1.14, 88)],
)
def test_real_statistics_match_readme(name, speed_rms, turn_rms):
    s = motion.motion_stats(motion.read_tum(shared(name)))
    assert s["speed_rms_m_s"] == pytest.approx(speed_rms, rel=0.05)
    assert s["turn_rate_rms_deg_s"] == pytest.approx(turn_rms, rel=0.05)


def test_generated_stays_in_floor_and_below_ceiling():
    for name in ("walk", "vigorous"):
        p = motion.generated_path(name, 60.0, 2, **LAB)
        assert p.pos[:, 0].min() >= 0.5 and p.pos[:, 0].max() <= 5.5
        assert p.pos[:, 1].min() >= 0.0 and p.pos[:, 1].max() <= 8.0
        assert p.pos[:, 2].max() <= 2.9 - 0.5
    small = dict(LAB, floor_min_xy=(2.5, 3.5), floor_max_xy=(3.5, 4.5))
    with pytest.raises(ValueError, match="too small"):
        motion.generated_path("walk", 10.0, 0, **small)


def test_cli_simulate_up_axis_in_json_and_warning_for_a_wrong_axis(capsys):
    import json

    from hiball import cli

    bvh = str(shared("bvh_cmu_01_01_head.tum"))
    assert cli.main(["simulate", "--path", bvh, "--duration", "1", "--camera", "design-pinhole", "--up-axis", "+y", "--json"]) == 0
    out, err = capsys.readouterr()
    rep = json.loads(out)
    assert rep["up_axis"] == "+y" and rep["path"]["up_axis"] == "+y"
    assert 0.95 <= rep["fraction_under_ceiling"] <= 1.0
    assert "warning" not in err
    assert cli.main(["simulate", "--path", bvh, "--duration", "1", "--camera", "design-pinhole", "--json"]) == 0
    out, err = capsys.readouterr()
    assert json.loads(out)["up_axis"] == "+z"
    assert f"warning: {bvh}:" in err and "--up-axis" in err
    with pytest.raises(SystemExit) as e:
        cli.main(["simulate", "--path", "walk", "--duration", "1", "--up-axis", "sideways"])
    assert e.value.code == 2 and "--up-axis" in capsys.readouterr().err
