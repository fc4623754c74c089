"""Sites (``hiball site``, ``--site``), the LED database store and file identities."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys

import pytest

from hiball import _hiball, cli
from hiball import site as site_mod
from hiball.calibrate import BenchConfig
from hiball.fileio import write_text_atomic

# The bench at 2 measurements per ray instead of 100: the same code path, 50x faster.
FAST_BENCH = BenchConfig(repeats=2)


@pytest.fixture(scope="module")
def made_site(tmp_path_factory):
    d = tmp_path_factory.mktemp("sites") / "mysite"
    summary = site_mod.init(d, balls=2, seed=3, bench=FAST_BENCH)
    return d, summary


def fresh_copy(made_site, tmp_path):
    d, _ = made_site
    out = tmp_path / "copy"
    shutil.copytree(d, out)
    return out


def run_cli(*argv: str) -> tuple[int, str, str]:
    p = subprocess.run([sys.executable, "-m", "hiball.cli", *argv], capture_output=True, text=True, timeout=300)
    return p.returncode, p.stdout, p.stderr


def test_init_makes_a_site_that_loads(made_site):
    d, s = made_site
    assert sorted(os.listdir(d)) == ["cameras", "site.toml", "tuning.json"]
    assert [b["name"] for b in s["balls"]] == ["ball0", "ball1"]
    assert [b["unit"] for b in s["balls"]] == ["sim-seed3-ball0", "sim-seed3-ball1"]
    assert s["simulation"]["seed"] == 3
    assert s["identity"]["layout_digest"] == _hiball.layout_digest(_hiball.Ceiling.unc_default())
    # Every file written records its identity.
    for b in s["balls"]:
        ident = json.loads(open(b["camera"]).read())["identity"]
        assert ident["ball_unit"] == b["unit"] and ident["sim_seed"] == 3 and ident["units"].startswith("SI")
    assert json.loads(open(d / "tuning.json").read())["identity"]["layout_digest"] == s["identity"]["layout_digest"]
    assert s["warnings"] == []


def test_init_refuses_a_non_empty_directory_and_writes_nothing(tmp_path):
    d = tmp_path / "full"
    d.mkdir()
    (d / "keep.txt").write_text("mine")
    with pytest.raises(ValueError, match="not empty"):
        site_mod.init(d, bench=FAST_BENCH)
    assert os.listdir(d) == ["keep.txt"]
    code, out, err = run_cli("site", "init", str(d))
    assert code == 2 and err.count("\n") == 1 and "not empty" in err and "--force" in err
    # A bad layout is refused before the bench runs, naming the file and line.
    bad = tmp_path / "bad.toml"
    bad.write_text("height_m = 2.9\n[[panel_grid]]\norigin_m = [0, 0]\ncolumnz = 3\n")
    code, out, err = run_cli("site", "init", str(tmp_path / "new"), "--layout", str(bad))
    assert code == 2 and f"{bad}:" in err and "columnz" in err
    assert not (tmp_path / "new").exists()
    assert [n for n in os.listdir(tmp_path) if n.startswith(".")] == []


def test_init_with_a_layout_file_and_force(tmp_path):
    layout = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "crates", "hiball-models", "data", "rectangle.toml")
    d = tmp_path / "rect"
    d.mkdir()
    (d / "old").write_text("x")
    s = site_mod.init(d, layout=layout, force=True, bench=FAST_BENCH)
    assert s["layout"] == "layout.toml" and s["ceiling"]["leds"] == len(_hiball.Ceiling.from_file(layout))
    assert not (d / "old").exists()


@pytest.mark.parametrize(
    "edit, needle",
    [
        (lambda d: _in_table(d, "[server]", "vrpn_prot = 1"), "vrpn_prot"),
        (lambda d: _append(d, "\n[tracker.filter]\nnot_a_key = 1\n"), "not_a_key"),
        (lambda d: _in_table(d, "[leds]", 'history = "many"'), "history"),
        (lambda d: os.remove(d / "cameras" / "ball1.json"), "does not exist"),
        (lambda d: shutil.copy(d / "cameras" / "ball0.json", d / "cameras" / "ball1.json"), "sim-seed3-ball0"),
        (lambda d: (d / "leds.json").write_text('{"format": "hiball-led-database", "version": 1, "leds": [{"posi'), "truncated"),
    ],
    ids=["typo", "tracker-typo", "wrong-type", "missing-calibration", "another-balls-calibration", "truncated-leds"],
)
def test_every_bad_site_file_is_one_error_line_and_exit_2(made_site, tmp_path, edit, needle):
    d = fresh_copy(made_site, tmp_path)
    edit(d)
    before = sorted(os.listdir(d))
    for argv in (["site", "show", str(d)], ["simulate", "--site", str(d), "--duration", "0.5"], ["serve", "--site", str(d), "--duration", "0.5"]):
        code, out, err = run_cli(*argv)
        assert code == 2, (argv, out, err)
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith(f"hiball {argv[0]}: error: ") and needle in lines[0], (argv, err)
        assert "Traceback" not in err
    assert sorted(os.listdir(d)) == before, "nothing written"


def _in_table(d, header, line):
    p = d / "site.toml"
    p.write_text(p.read_text().replace(header + "\n", header + "\n" + line + "\n", 1))


def _append(d, text):
    with open(d / "site.toml", "a") as f:
        f.write(text)


def test_site_errors_name_the_line_and_key(made_site, tmp_path):
    d = fresh_copy(made_site, tmp_path)
    n_lines = len((d / "site.toml").read_text().splitlines())
    _append(d, "\n[acquire]\nscan_strid = 13\n")
    with pytest.raises(ValueError) as e:
        site_mod.load(d)
    assert str(e.value).startswith(f"{d / 'site.toml'}:{n_lines + 3}:") and "scan_strid" in str(e.value)


def test_serve_with_a_site_saves_the_led_database_from_balls_in_lock(made_site, tmp_path):
    d = fresh_copy(made_site, tmp_path)
    _in_table(d, "[server]", "vrpn_port = 0\nhttp_port = 0\nviewer = false")
    _in_table(d, "[leds]", "save_interval_s = 0.5\nhistory = 2")
    code, out, err = run_cli("serve", "--site", str(d), "--duration", "2.5", "--json")
    assert code == 0, err
    summary = json.loads(out)
    assert [b["name"] for b in summary["balls"]] == ["ball0", "ball1"]
    leds = summary["leds"]
    assert leds["saved"] >= 2 and leds["rejected"] == 0, leds
    current = json.loads((d / "leds.json").read_text())
    assert current["identity"]["sim_seed"] == 3
    assert len(os.listdir(d / "leds.history")) == 2
    # The next run starts from the saved map and the site still loads.
    assert site_mod.load(d)["leds"]["exists"]
    code, out, err = run_cli("simulate", "--site", str(d), "--duration", "1", "--json")
    assert code == 0, err
    assert json.loads(out)["config"]["led_database"] == str(d / "leds.json")


def _map_json(ceiling=None, seed=1) -> tuple[str, str]:
    """An LED map of a short run: (the file a run writes, with identity; the same map as a
    file from before identities, without)."""
    from hiball import lab

    the_lab, _ = lab.build_lab("stationary", duration_s=0.3, seed=seed, ceiling=ceiling)
    run = lab.simulate(the_lab, duration_s=0.2)
    return run["led_database_json"], lab.Tracker(the_lab)._inner.led_database_json()


def test_files_of_another_seed_or_unit_warn_and_another_ceiling_is_refused(tmp_path):
    out = tmp_path / "run1"
    code, _, err = run_cli("simulate", "--path", "walk", "--duration", "1", "--seed", "1", "--out", str(out))
    assert code == 0, err
    leds = out / "leds.json"
    assert json.loads(leds.read_text())["identity"]["sim_seed"] == 1
    assert "# identity:" in (out / "estimate.tum").read_text().splitlines()[1]
    code, _, err = run_cli("simulate", "--path", "walk", "--duration", "0.5", "--seed", "2", "--leds", str(leds))
    assert code == 0 and "warning" in err and "seed 1" in err and "seed 2" in err and str(leds) in err
    code, _, err = run_cli("simulate", "--path", "walk", "--duration", "0.5", "--seed", "1", "--leds", str(leds))
    assert code == 0 and "warning" not in err
    # An old file without identity still loads, with a note.
    _, old = _map_json()
    assert "identity" not in json.loads(old)
    (tmp_path / "old.json").write_text(old)
    code, _, err = run_cli("simulate", "--path", "walk", "--duration", "0.5", "--seed", "1", "--leds", str(tmp_path / "old.json"))
    assert code == 0 and "no identity" in err, err
    # Another ceiling's map is refused, naming the file.
    other, _ = _map_json(ceiling=_hiball.Ceiling.rectangle(4, 4, 2.95))
    (tmp_path / "other.json").write_text(other)
    code, _, err = run_cli("simulate", "--path", "walk", "--duration", "0.5", "--seed", "1", "--leds", str(tmp_path / "other.json"))
    assert code == 2 and "another ceiling" in err and "other.json" in err, err


def test_a_camera_file_of_another_unit_warns(made_site, tmp_path):
    d, s = made_site
    cam = s["balls"][0]["camera"]  # unit sim-seed3-ball0
    code, _, err = run_cli("simulate", "--path", "walk", "--duration", "0.5", "--seed", "1", "--camera-file", cam)
    assert code == 0 and "sim-seed3-ball0" in err and "sim-seed1-ball0" in err and err.count("warning") == 1, err


def test_damaged_led_database_names_the_file(tmp_path):
    p = tmp_path / "leds.json"
    code, _, err = run_cli("simulate", "--path", "walk", "--duration", "1", "--out", str(tmp_path / "r"))
    text = (tmp_path / "r" / "leds.json").read_text()
    p.write_text(text.replace("0.", "1.", 1))
    code, _, err = run_cli("simulate", "--duration", "0.5", "--leds", str(p))
    assert code == 2 and str(p) in err and "checksum" in err, err
    p.write_text(text[: len(text) // 3])
    code, _, err = run_cli("simulate", "--duration", "0.5", "--leds", str(p))
    assert code == 2 and str(p) in err and "truncated" in err, err


def test_write_text_atomic_leaves_no_temporary(tmp_path):
    p = tmp_path / "x.txt"
    write_text_atomic(p, "a")
    write_text_atomic(p, "b")
    assert p.read_text() == "b" and os.listdir(tmp_path) == ["x.txt"]


def test_cli_registers_site():
    assert "site" in cli.COMMANDS
