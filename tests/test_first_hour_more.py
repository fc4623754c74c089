"""More of what a new user meets in the first hour: README examples that name only inputs that
ship, every command described in its --help, the coupon counted the same everywhere, options a
device would ignore refused, the noise analysis labelled for what it measured, a demo of one
path said so, and Ctrl-C from a terminal (to the whole process group) stopping a parallel tune."""

from __future__ import annotations

import argparse
import math
import os
import pydoc
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from hiball import analysis, cli, motion, tune

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "crates" / "hiball-models" / "data"


def _readme_commands() -> list[list[str]]:
    """Every ``hiball …`` command of the README (code spans and blocks), as tokens."""
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    spans = re.findall(r"`([^`\n]*)`", text) + re.findall(r"^(hiball [^\n]*)$", text, flags=re.M)
    found = []
    for span in spans:
        for part in re.split(r"&&|;|\|(?=\s*hiball)|#", span):
            m = re.match(r"\s*(hiball [a-z][a-z-]*\b.*)", part)
            if m:
                found.append(m.group(1).split())
    return found


def _is_placeholder(value: str) -> bool:
    return any(c.isupper() for c in value) or any(c in value for c in "[]…|\\")


def test_readme_examples_name_only_motion_inputs_that_ship():
    """Every path the README's commands name (--path, --paths, --holdout) is a built-in path or a
    file in the repository, so an example can be typed as written."""
    named = []
    for tokens in _readme_commands():
        for opt, value in zip(tokens, tokens[1:]):
            if opt in ("--path", "--paths", "--holdout") and not _is_placeholder(value):
                named += [item.partition("=")[2] or item for item in value.split(",")]
    assert len(named) >= 2, named  # the README's examples were found
    missing = [v for v in named if v not in motion.GENERATED_PATH_NAMES and not (ROOT / v).is_file()]
    assert not missing, missing


def test_the_readme_tune_example_passes_the_checks_made_before_any_run(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    tunes = [t for t in _readme_commands() if t[:2] == ["hiball", "tune"] and not any(_is_placeholder(v) for v in t)]
    assert tunes, "the README shows a runnable hiball tune command"
    for tokens in tunes:
        args = cli.build_parser().parse_args(tokens[1:])
        tune.check_paths([*args.paths, *args.holdout])  # raises for a path that is not shipped


def _subparsers() -> dict[str, argparse.ArgumentParser]:
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(sub.choices)


@pytest.mark.parametrize("name", [c.replace("_", "-") for c in cli.COMMANDS])
def test_every_command_describes_itself_in_its_help(name):
    p = _subparsers()[name]
    assert p.description and len(p.description.split()) >= 8, f"hiball {name} --help has no description"
    help_text = p.format_help()
    usage_end = help_text.index("\n\n")
    assert p.description.split()[0] in help_text[usage_end:], help_text[:400]
    # ... and the command list of ``hiball --help`` says in a line what it does.
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    (entry,) = [c for c in sub._choices_actions if c.dest == name]
    assert entry.help and len(entry.help.split()) >= 4, entry.help


def _count_claims(text: str) -> list[tuple[int, str]]:
    """``(N, word)`` for every "N dimples" / "N holes" / "N-hole" / "N conical dimples" in ``text``."""
    out = []
    for n, word in re.findall(r"\b(\d+)(?:[ -](?:conical|measured))?[ -](dimples?|holes?)\b", text):
        if int(n) >= 20:  # the coupon's counts, not "the 9-hole rows"
            out.append((int(n), word.rstrip("s")))
    return out


def test_the_coupon_is_counted_the_same_everywhere():
    """The paper's coupon has 27 holes: 26 conical dimples and the centre one drilled through
    (§6.1.3). The README, ``coupon --help``, the report and the package's help say so alike."""
    from hiball import probe

    assert probe.COUPON_ROWS * probe.COUPON_COLUMNS == 27 and 1 <= probe.MOUNT_HOLE <= 27
    texts = {
        "README.md": (ROOT / "README.md").read_text(encoding="utf-8"),
        "hiball --help": cli.build_parser().format_help(),
        "hiball coupon --help": _subparsers()["coupon"].format_help(),
        "hiball report --help": _subparsers()["report"].format_help(),
        "help(hiball.probe)": pydoc.render_doc("hiball.probe", renderer=pydoc.plaintext),
        "help(hiball.report)": pydoc.render_doc("hiball.report", renderer=pydoc.plaintext),
        "the report's text (hiball/report.py)": (ROOT / "python" / "hiball" / "report.py").read_text(encoding="utf-8"),
    }
    expected = {"dimple": 26, "hole": 27}
    wrong = {where: claims for where, t in texts.items() if (claims := [c for c in _count_claims(t) if c[0] != expected[c[1]]])}
    assert not wrong, wrong
    # A count of holes alone reads as the number measured: wherever it is given, so are the dimples.
    holes_alone = [where for where, t in texts.items() if (27, "hole") in _count_claims(t) and (26, "dimple") not in _count_claims(t)]
    assert not holes_alone, holes_alone
    assert (26, "dimple") in _count_claims(texts["README.md"]) and (26, "dimple") in _count_claims(texts["hiball coupon --help"])


def test_architecture_describes_the_offline_tools_as_they_are():
    text = (ROOT / "ARCHITECTURE.md").read_text(encoding="utf-8")
    assert "later, the" not in re.sub(r"\s+", " ", text), "the offline tools exist; ARCHITECTURE.md still promises them for later"
    for command in ("calibrate", "tune", "analyze", "coupon", "report"):
        assert command in cli.COMMANDS


# --- Options a device would ignore are refused before anything connects. -----------------------


def _run(args: list[str], cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "hiball.cli", *args], cwd=cwd, capture_output=True, text=True, timeout=120)


# Nothing listens on port 9 (discard): a command that tried to connect would fail on that instead.
_NOWHERE = "tcp://127.0.0.1:9"


@pytest.mark.parametrize(
    "cmd,args,flag",
    [
        ("simulate", ["--camera-file", "cam.json", "--camera", "design-pinhole"], "--camera"),
        ("simulate", ["--camera-file", "cam.json", "--layout", str(DATA / "rectangle.toml")], "--layout"),
        ("simulate", ["--camera-file", "cam.json", "--leds", "cam.json"], "--leds"),
        ("simulate", ["--camera-file", "cam.json", "--path", "walk"], "--path"),
        ("simulate", ["--camera-file", "cam.json", "--led-error-mm", "1"], "--led-error-mm"),
        ("simulate", ["--camera-file", "cam.json", "--start-from-truth"], "--start-from-truth"),
        ("serve", ["--camera-file", "cam.json", "--camera", "design-pinhole", "--vrpn-port", "0", "--http-port", "0"], "--camera"),
        ("serve", ["--camera-file", "cam.json", "--layout", str(DATA / "rectangle.toml"), "--vrpn-port", "0", "--http-port", "0"], "--layout"),
        ("serve", ["--camera-file", "cam.json", "--balls", "2", "--vrpn-port", "0", "--http-port", "0"], "--balls"),
    ],
    ids=lambda v: v if isinstance(v, str) and v.startswith("-") else None,
)
def test_a_device_run_refuses_options_of_the_simulated_lab(tmp_path, cmd, args, flag):
    from hiball.ball import CameraModel

    CameraModel.pinhole().write_json(tmp_path / "cam.json")
    r = _run([cmd, "--device", _NOWHERE, *args, "--duration", "0.5"], tmp_path)
    assert r.returncode == 2, (r.returncode, r.stderr)
    lines = r.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"hiball {cmd}: error: {flag}:"), r.stderr
    assert "only with --device sim" in lines[0] and "Connection refused" not in lines[0]
    assert r.stdout == "" and "Traceback" not in r.stderr


def test_serve_refuses_balls_that_disagree_with_the_named_paths_before_serving(tmp_path):
    r = _run(["serve", "--balls", "3", "--path", "a=walk,b=slow", "--vrpn-port", "0", "--http-port", "0", "--duration", "0.5"], tmp_path)
    assert r.returncode == 2
    assert r.stderr.splitlines() == ["hiball serve: error: --balls 3 but --path lists 2 paths"], r.stderr
    r = _run(["serve", "--balls", "2", "--path", "a=walk,b=slow", "--vrpn-port", "0", "--no-viewer", "--duration", "0.3", "--json"], tmp_path)
    assert r.returncode == 0, r.stderr
    import json

    assert [b["name"] for b in json.loads(r.stdout)["balls"]] == ["a", "b"]


def test_serve_tracks_on_the_layout_it_is_given(tmp_path):
    """``serve --layout``: the recording's identity is that ceiling's."""
    from hiball import _hiball, record
    from hiball.ceiling import Ceiling

    layout = DATA / "rectangle.toml"
    rec = tmp_path / "r.mcap"
    r = _run(["serve", "--layout", str(layout), "--duration", "0.3", "--vrpn-port", "0", "--no-viewer", "--record", str(rec)], tmp_path)
    assert r.returncode == 0, r.stderr
    digest = record.read(rec)["metadata"]["identity"]["layout_digest"]
    assert digest == _hiball.layout_digest(Ceiling.from_file(str(layout)))
    assert digest != _hiball.layout_digest(Ceiling.unc_default())


# --- The noise analysis says what it measured. ------------------------------------------------


def _rotation_z(angle):
    return np.c_[np.zeros((len(angle), 2)), np.sin(angle / 2), np.cos(angle / 2)]


def _quat_mul(a, b):
    ax, ay, az, aw = a.T
    bx, by, bz, bw = b.T
    return np.c_[aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz]


def _moving_pair(rng):
    """A walking, turning truth and an estimate with 0.2 mm / 0.03 deg white noise on it."""
    t = np.arange(20000) / 1000.0
    walk = np.stack([0.5 * np.sin(2 * np.pi * 0.3 * t), 0.2 * np.cos(2 * np.pi * 0.5 * t), 1.6 + 0.01 * np.sin(2 * np.pi * 0.7 * t)], axis=1)
    q_true = _rotation_z(0.8 * np.sin(2 * np.pi * 0.2 * t))
    rv = rng.normal(0, math.radians(0.03), (len(t), 3))
    ang = np.linalg.norm(rv, axis=1, keepdims=True)
    dq = np.c_[rv / ang * np.sin(ang / 2), np.cos(ang / 2)]
    est = motion.Trajectory(t, walk + rng.normal(0, 0.2e-3, walk.shape), _quat_mul(q_true, dq))
    return est, motion.Trajectory(t, walk, q_true)


def test_with_a_truth_both_std_figures_are_of_the_tracking_error():
    est, truth = _moving_pair(np.random.default_rng(11))
    rep = analysis.analyze(est, truth)
    assert rep["stationary"] is False and rep["stationary_std_of"] == "tracking error"
    # Of the error, not of the motion (metres and radians of it): position and orientation alike.
    assert rep["stationary_std_position_mm"] == pytest.approx(0.2, rel=0.05)
    assert rep["stationary_std_orientation_deg"] == pytest.approx(0.03, rel=0.05)
    alone = analysis.analyze(est)
    assert math.isnan(alone["stationary_std_position_mm"]) and math.isnan(alone["stationary_std_orientation_deg"])


def test_analyze_labels_say_what_was_measured(tmp_path, capsys):
    est, truth = _moving_pair(np.random.default_rng(12))
    motion.write_tum(tmp_path / "est.tum", est)
    motion.write_tum(tmp_path / "truth.tum", truth)
    assert cli.main(["analyze", str(tmp_path / "est.tum")]) == 0
    alone = capsys.readouterr().out
    assert cli.main(["analyze", str(tmp_path / "est.tum"), str(tmp_path / "truth.tum")]) == 0
    with_truth = capsys.readouterr().out
    for out in (alone, with_truth):
        assert "applies" not in out and "std (stationary)" not in out, out
        assert re.search(r"^noise \(§6\.1\.2\) .*high-pass, as the ball moves", out, flags=re.M), out
    # A moving record without truth prints no plain std: it would be the motion, not noise.
    assert not re.search(r"^std", alone, flags=re.M), alone
    (row,) = [ln for ln in with_truth.splitlines() if ln.startswith("std of the tracking error")]
    mm, deg = (float(x) for x in re.findall(r"([\d.]+) (?:mm|deg)", row))
    assert mm == pytest.approx(0.2, rel=0.05) and deg == pytest.approx(0.03, rel=0.05), row


# --- The demo of one path, and Ctrl-C from a terminal. -----------------------------------------


def test_a_demo_of_one_path_says_the_one_path(tmp_path, capsys):
    assert cli.main(["demo", "--paths", "stationary", "--duration", "1", "--out", str(tmp_path / "d")]) == 0
    out = capsys.readouterr().out
    assert "over all 1 paths" not in out and "over the one path" in out, out


def test_ctrl_c_from_a_terminal_stops_a_parallel_tune_and_its_workers(tmp_path):
    """A terminal's Ctrl-C signals the whole process group: one line, exit status 130, no
    traceback, no process left running, nothing written, though the runs are on the Rust pool's
    threads when it comes."""
    argv = [sys.executable, "-m", "hiball.cli", "tune", "--out", "t.json", "--paths", "walk,slow", "--seeds", "1", "--duration", "600", "--workers", "2"]
    proc = subprocess.Popen(argv, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    pgid = proc.pid
    try:
        deadline = time.monotonic() + 120
        # Working: the pool's worker threads exist (more than the main thread).
        while len(_threads(pgid)) < 3:
            assert proc.poll() is None, f"exited early: {proc.returncode} {proc.stderr.read() if proc.stderr else ''}"
            assert time.monotonic() < deadline, "the workers never started"
            time.sleep(0.1)
        time.sleep(2.0)
        sent = time.monotonic()
        os.killpg(pgid, signal.SIGINT)
        out, err = proc.communicate(timeout=60)
        took = time.monotonic() - sent
        deadline = time.monotonic() + 20
        while _group_members(pgid) and time.monotonic() < deadline:
            time.sleep(0.1)
        left = _group_members(pgid)
    finally:
        if proc.poll() is None:
            os.killpg(pgid, signal.SIGKILL)
            proc.communicate()
    assert "Traceback" not in err + out and "KeyboardInterrupt" not in err, err
    assert proc.returncode == 130, (proc.returncode, err)
    assert err.splitlines()[-1] == "hiball tune: interrupted", err
    assert took < 30, took
    assert not left, f"processes left running: {left}"
    assert not (tmp_path / "t.json").exists()


def _threads(pid: int) -> list[str]:
    """The threads of process ``pid`` (none once it has gone)."""
    try:
        return [t.name for t in Path(f"/proc/{pid}/task").iterdir()]
    except OSError:
        return []


def _group_members(pgid: int) -> list[int]:
    """Live (not zombie) processes of process group ``pgid``, from /proc."""
    members = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / "stat").read_text()
        except OSError:
            continue
        fields = stat[stat.rindex(")") + 2 :].split()
        if int(fields[2]) == pgid and fields[0] != "Z":
            members.append(int(d.name))
    return members


def test_a_malformed_led_database_names_the_file_and_line(tmp_path, capsys):
    """Not "LED database:LINE: …": the error names the file the user gave."""
    from hiball import lab

    the_lab, _ = lab.build_lab("stationary", duration_s=0.3, seed=1)
    text = lab.simulate(the_lab, duration_s=0.2)["led_database_json"]
    start = text.index("\n", len(text) // 2) + 1  # a line in the middle, begun with a stray byte
    bad = tmp_path / "leds.json"
    bad.write_text(text[:start] + "@" + text[start:])
    line = text[:start].count("\n") + 1
    assert cli.main(["simulate", "--duration", "0.3", "--leds", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"hiball simulate: error: {bad}:{line}:"), err
    assert "LED database:" not in err.replace("not an LED database", "")


def test_the_layout_files_these_tests_use_exist():
    assert (DATA / "rectangle.toml").is_file(), DATA
