"""``hiball lab``: the summary, --json, --coverage, --png, layouts, and bad input (run in-process)."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np
import pytest

from hiball import cli
from hiball.ceiling import Ceiling
from hiball.commands import lab as lab_cmd
from hiball.plots import clip_polygon_to_box

DATA = Path(__file__).resolve().parents[1] / "crates" / "hiball-models" / "data"
PANEL_AREA_M2 = 0.61**2


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    rc = cli.main(["lab", *argv])
    out = capsys.readouterr()
    return rc, out.out, out.err


def run_json(capsys: pytest.CaptureFixture[str], *argv: str) -> dict:
    rc, out, err = run(capsys, "--json", *argv)
    assert rc == 0, err
    return json.loads(out)


def test_summary_text_names_the_lab_and_its_figures(capsys):
    rc, out, err = run(capsys)
    assert rc == 0, err
    assert "UNC HiBall lab" in out
    assert "3,008" in out
    assert "26: 6 primary, 20 secondary" in out
    assert "max under 6°" in out
    assert "2.95 m" in out
    assert "Floor of the built-in motion paths" in out
    assert "per cycle" in out


def test_json_has_the_required_fields_as_numbers(capsys):
    d = run_json(capsys)
    for key in ("leds", "panels", "views", "primary_views", "max_view_fov_deg", "ceiling_height_m"):
        assert isinstance(d[key], (int, float)) and not isinstance(d[key], bool), key
    assert abs(d["leds"] - 3000) < 100 and d["leds"] == len(Ceiling.unc_default())
    assert d["views"] == 26
    assert d["primary_views"] == 6
    assert 0 < d["max_view_fov_deg"] < 6
    assert d["hiball"]["min_view_fov_deg"] <= d["max_view_fov_deg"]
    assert d["ceiling_height_m"] == pytest.approx(Ceiling.unc_default().height_m)
    c = d["ceiling"]
    assert sum(c["chain_lengths"]) == d["panels"] == 94
    assert c["ports"] == 4
    assert c["area_under_leds_m2"] == pytest.approx(d["panels"] * PANEL_AREA_M2, rel=0.01)
    assert c["size_xy_m"][0] == pytest.approx(c["bounds_max_xy_m"][0] - c["bounds_min_xy_m"][0])
    room = d["room"]
    assert all(room["floor_min_xy_m"][i] < room["centre_xy_m"][i] < room["floor_max_xy_m"][i] for i in range(2))
    s = d["sensor"]["typical"]
    assert s["cycle_s"] > 0 and s["cycles_per_s"] == pytest.approx(1 / s["cycle_s"])
    assert 0 < s["led_on_s"] <= 200e-6  # the LED limit (§4.2)
    assert "coverage" not in d and "png" not in d


@pytest.mark.parametrize("layout", [None, "example_layout.toml"])  # the small example: some poses see few views
def test_coverage_statistics_are_consistent(capsys, layout):
    extra = ["--layout", str(DATA / layout)] if layout else []
    d = run_json(capsys, "--coverage", "--grid-step", "0.5", "--seed", "3", *extra)
    cov = d["coverage"]
    assert cov["grid_step_m"] == 0.5 and cov["seed"] == 3 and cov["wall_s"] >= 0
    assert [h["label"] for h in cov["heights"]] == ["standing", "crouching"]
    assert [h["height_m"] for h in cov["heights"]] == [1.7, 1.0]
    assert sum(h["poses"] for h in cov["heights"]) == cov["poses"] > 0
    for h in cov["heights"]:
        vs = h["views_seeing"]
        hist = np.array(vs["histogram"])
        assert len(hist) == 27 and hist.sum() == h["poses"]
        # The summary statistics agree with the histogram they come from.
        assert vs["mean"] == pytest.approx((hist * np.arange(27)).sum() / hist.sum())
        assert hist[int(vs["min"])] > 0 and hist[: int(vs["min"])].sum() == 0
        assert hist[int(vs["max"])] > 0 and hist[int(vs["max"]) + 1 :].sum() == 0
        assert vs["min"] <= vs["p5"] <= vs["p50"] <= vs["p95"] <= vs["max"]
        frac = h["fraction_at_least_views"]
        for n in (1, 3, 5):
            assert frac[str(n)] == pytest.approx(hist[n:].sum() / hist.sum())
        assert frac["1"] >= frac["3"] >= frac["5"]
        lv = h["leds_per_seeing_view"]
        assert 1 <= lv["min"] <= lv["p50"] <= lv["max"]
    if layout:
        assert any(0 < h["fraction_at_least_views"]["5"] < 1 for h in cov["heights"])
        return
    # Standing under the UNC ceiling, the HiBall sees LEDs in several views at every pose.
    standing = cov["heights"][0]
    assert standing["fraction_at_least_views"]["1"] == 1.0
    assert standing["views_seeing"]["p50"] >= 5


def test_coverage_is_deterministic_for_a_seed_and_changes_with_it(capsys):
    def cov(seed: str) -> list:
        return run_json(capsys, "--coverage", "--grid-step", "0.5", "--seed", seed)["coverage"]["heights"]

    assert cov("5") == cov("5")
    assert cov("5") != cov("6")


def test_coverage_text_table(capsys):
    rc, out, err = run(capsys, "--coverage", "--grid-step", "0.5")
    assert rc == 0, err
    assert "views seeing >= 1 LED, per pose" in out
    assert "standing 1.7 m" in out and "crouching 1.0 m" in out
    assert "histogram" in out


def test_png_is_written(capsys, tmp_path):
    png = tmp_path / "footprints.png"
    d = run_json(capsys, "--png", str(png))
    data = png.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    assert len(data) > 30_000
    assert [p.name for p in tmp_path.iterdir()] == ["footprints.png"]  # no temporary left behind
    umask = os.umask(0)
    os.umask(umask)
    assert png.stat().st_mode & 0o777 == 0o666 & ~umask  # an ordinary file's mode, not mkstemp's 0600
    info = d["png"]
    assert info["views_seeing"] == d["pose"]["views_seeing"] == sum(1 for n in info["leds_seen_per_view"] if n > 0)
    assert 1 <= info["views_seeing"] <= 26
    assert sorted(info["drawn_views"] + info["off_plot_views"] + info["no_footprint_views"]) == list(range(26))
    # The default pose is the floor centre at standing head height, top lens up.
    assert d["pose"]["position_m"][:2] == pytest.approx(d["room"]["centre_xy_m"])
    assert d["pose"]["position_m"][2] == 1.7
    assert d["pose"]["quat_xyzw"] == pytest.approx([0, 0, 0, 1])


def test_png_with_a_tilted_pose_text_output(capsys, tmp_path):
    png = tmp_path / "tilted.png"
    rc, out, err = run(capsys, "--png", str(png), "--pose", "1.5,6,1.0,45,30,10")
    assert rc == 0, err
    assert png.stat().st_size > 30_000
    assert "At (1.50, 6.00, 1.00) m, yaw 45°, pitch 30°, roll 10°" in out
    assert f"wrote {png}" in out


def test_seen_led_sets_agree_with_views_seeing():
    ceiling, the_lab, room = lab_cmd.load_lab(None, 2)
    rng = np.random.default_rng(7)
    (x0, y0), (x1, y1) = ceiling.bounds_xy()
    for _ in range(5):
        pose = lab_cmd.parse_pose(
            f"{rng.uniform(x0, x1)},{rng.uniform(y0, y1)},{rng.uniform(0.8, 1.9)},{rng.uniform(-180, 180)},{rng.uniform(-40, 40)},{rng.uniform(-40, 40)}"
        )
        seen = lab_cmd.seen_leds(the_lab, pose)
        counts = the_lab.views_seeing(pose["position_m"], pose["quat_xyzw"], margin_m=lab_cmd.MARGIN_M)
        assert [len(s) for s in seen] == list(counts)
        assert all(len(np.unique(s)) == len(s) for s in seen)


def test_rectangle_layout_file(capsys):
    d = run_json(capsys, "--layout", str(DATA / "rectangle.toml"))
    assert d["ceiling"]["name"] == "rectangle 6x8"
    assert d["leds"] == 1536 and d["panels"] == 48
    assert d["ceiling_height_m"] == 3.0
    assert d["ceiling"]["area_under_leds_m2"] == pytest.approx(48 * PANEL_AREA_M2, rel=0.01)
    assert d["ceiling"]["layout_file"] == str((DATA / "rectangle.toml").resolve())


@pytest.mark.parametrize(
    "name, area_m2",
    [("checkerboard.toml", 32 * PANEL_AREA_M2), ("strips.toml", 12 * 0.5 * 60 * 0.1)],  # 12 strips 0.5 m apart, 60 LEDs 0.1 m apart
)
def test_sparse_layouts_get_a_walking_floor(capsys, tmp_path, name, area_m2):
    png = tmp_path / "x.png"
    d = run_json(capsys, "--layout", str(DATA / name), "--coverage", "--grid-step", "0.5", "--png", str(png))
    # the default room closes the gaps between checkerboard panels and between strips
    room = d["room"]
    assert room is not None
    assert min(room["size_xy_m"]) >= 2.5
    assert d["ceiling"]["area_under_leds_m2"] == pytest.approx(area_m2, rel=0.01)
    assert d["coverage"]["poses"] > 0
    assert png.stat().st_size > 20_000


def test_malformed_layout_names_file_and_line(capsys, tmp_path):
    bad = tmp_path / "bad_layout.toml"
    bad.write_text('version = 1\nname = "broken"\nheight_m = "high"\n')
    rc, out, err = run(capsys, "--layout", str(bad))
    assert rc == 2
    assert out == ""
    assert f"{bad}:3:" in err


def test_missing_layout_file_is_an_error(capsys, tmp_path):
    missing = tmp_path / "nowhere.toml"
    # Refused while the command line is parsed, before any work: argparse's usage error.
    with pytest.raises(SystemExit) as e:
        cli.main(["lab", "--layout", str(missing)])
    assert e.value.code == 2
    assert str(missing) in capsys.readouterr().err


@pytest.mark.parametrize("pose", ["1,2,3", "1,2,3,4,5", "a,b,c,d", "1,2,nan,0", ""])
def test_bad_pose_is_a_usage_error(capsys, pose):
    with pytest.raises(SystemExit) as e:
        cli.main(["lab", "--pose", pose])
    assert e.value.code == 2
    assert "--pose" in capsys.readouterr().err


@pytest.mark.parametrize("step", ["0", "-1", "0.001", "x"])
def test_bad_grid_step_is_a_usage_error(capsys, step):
    with pytest.raises(SystemExit) as e:
        cli.main(["lab", "--coverage", "--grid-step", step])
    assert e.value.code == 2
    assert "--grid-step" in capsys.readouterr().err


def _rot(axis: str, deg: float) -> np.ndarray:
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return {
        "x": np.array([[1, 0, 0], [0, c, -s], [0, s, c]]),
        "y": np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]),
        "z": np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]),
    }[axis]


@pytest.mark.parametrize("ypr", [(0, 0, 0), (90, 0, 0), (30, 20, -10), (-150, 80, 170)])
def test_pose_angles_are_z_y_x(ypr):
    pose = lab_cmd.parse_pose("1,2,3," + ",".join(map(str, ypr)))
    q = np.array(pose["quat_xyzw"])
    assert np.linalg.norm(q) == pytest.approx(1)
    expected = _rot("z", ypr[0]) @ _rot("y", ypr[1]) @ _rot("x", ypr[2])
    assert lab_cmd.rotation_from_quat(q) == pytest.approx(expected, abs=1e-12)
    assert pose["position_m"] == [1, 2, 3]


def test_clip_polygon_to_box():
    square = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])
    clipped = clip_polygon_to_box(square, (0.0, 0.0), (5.0, 5.0))
    x, y = clipped[:, 0], clipped[:, 1]
    area = 0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))
    assert area == pytest.approx(1.0)
    assert len(clip_polygon_to_box(square, (2.0, 2.0), (3.0, 3.0))) == 0
