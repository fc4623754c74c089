"""Bad input files are caught evenly, and ``hiball simulate --out DIR`` is written as one set.

Each test names the defect it guards against."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from hiball import _hiball, cli, motion, tune
from hiball.fileio import MANIFEST, begin_output_set, check_output_set, read_text


def _cli(args: list[str], cwd: Path, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "hiball.cli", *args], cwd=cwd, capture_output=True, text=True, timeout=timeout)


@pytest.mark.parametrize("option", ["--leds", "--tuning"])
def test_dev_zero_is_refused_with_a_message_not_a_memory_error(tmp_path, option):
    # Defect: `--leds /dev/zero` or `--tuning /dev/zero` allocated 5 GB and ended in a Python
    # MemoryError traceback. Now the read stops at the bound and the message names the file.
    r = _cli(["simulate", "--duration", "0.1", option, "/dev/zero"], tmp_path)
    assert r.returncode == 2, r.stderr
    assert "/dev/zero" in r.stderr and "longer than" in r.stderr, r.stderr
    assert "Traceback" not in r.stderr and "MemoryError" not in r.stderr


def test_non_utf8_input_names_the_file_line_and_byte_offset(tmp_path):
    # Defect: non-UTF-8 input gave a bare codec error, and --leds errors did not name the file.
    bad = tmp_path / "leds.json"
    bad.write_bytes(b'{\n "format": "hiball-led-database",\n "x": "\xe9t\xe9"\n}\n')
    r = _cli(["simulate", "--duration", "0.1", "--leds", str(bad)], tmp_path)
    assert r.returncode == 2, r.stderr
    assert f"{bad}:3:" in r.stderr and "byte offset" in r.stderr and "0xe9" in r.stderr, r.stderr
    assert "Traceback" not in r.stderr
    with pytest.raises(ValueError, match="not UTF-8"):
        read_text(bad, "LED database")


def test_a_one_digit_change_in_a_tuning_file_is_refused_and_a_hand_written_one_loads(tmp_path):
    # Defect: a one-digit change in a tuning file was accepted silently.
    good = tmp_path / "tuning.json"
    tune.write_tuning(good, {"format": tune.FORMAT, "version": 1, "tracker": {"filter": {"measurement_variance_floor_m2": 2.5e-10}}})
    assert tune.load_tuning(good) == {"filter": {"measurement_variance_floor_m2": 2.5e-10}}
    damaged = tmp_path / "damaged.json"
    damaged.write_text(good.read_text().replace("2.5e-10", "2.6e-10"))
    with pytest.raises(ValueError, match="damaged.json.*checksum does not match"):
        tune.load_tuning(damaged)
    hand = tmp_path / "hand.json"
    doc = json.loads(good.read_text())
    del doc["checksum"]
    doc["tracker"]["filter"]["measurement_variance_floor_m2"] = 2.6e-10
    hand.write_text(json.dumps(doc))
    assert tune.load_tuning(hand) == {"filter": {"measurement_variance_floor_m2": 2.6e-10}}


def test_a_one_digit_change_in_a_written_tum_file_is_refused(tmp_path):
    # Defect: a one-digit change in a TUM file was accepted silently.
    traj = motion.Trajectory([0.0, 0.5, 1.0], [[1.0, 2.0, 3.0], [1.0, 2.0, 3.25], [1.0, 2.0, 3.5]], [[0.0, 0.0, 0.0, 1.0]] * 3)
    p = tmp_path / "a.tum"
    motion.write_tum(p, traj)
    assert p.read_text().splitlines()[-1].startswith("# hiball-checksum: crc32c:")
    assert list(motion.read_tum(p).pos[:, 2]) == [3.0, 3.25, 3.5]
    p.write_text(p.read_text().replace("3.25", "3.35"))
    with pytest.raises(ValueError, match=r"a\.tum:\d+:.*checksum does not match"):
        motion.read_tum(p)
    hand = tmp_path / "hand.tum"
    hand.write_text("# by hand\n0 1 2 3 0 0 0 1\n1 1 2 3.5 0 0 0 1\n")
    assert len(motion.read_tum(hand).t) == 2


def test_out_is_one_set_and_a_file_of_another_run_is_refused(tmp_path, capsys):
    # Defect: --out wrote its files independently, so after a kill `hiball analyze` silently
    # paired a new estimate.tum with an old truth.tum. The manifest ties them together.
    out = tmp_path / "run"
    assert cli.main(["simulate", "--path", "slow", "--duration", "1", "--seed", "3", "--out", str(out), "--json"]) == 0
    capsys.readouterr()
    manifest = json.loads((out / MANIFEST).read_text())
    assert manifest["complete"] and sorted(manifest["files"]) == ["estimate.tum", "leds.json", "truth.tum"]
    assert cli.main(["analyze", str(out / "estimate.tum"), str(out / "truth.tum"), "--json"]) == 0
    capsys.readouterr()
    # another run's estimate put beside this run's truth
    other = tmp_path / "other"
    assert cli.main(["simulate", "--path", "slow", "--duration", "1", "--seed", "4", "--out", str(other), "--json"]) == 0
    capsys.readouterr()
    os.replace(other / "estimate.tum", out / "estimate.tum")
    assert cli.main(["analyze", str(out / "estimate.tum"), str(out / "truth.tum")]) == 2
    assert "another run" in capsys.readouterr().err
    # a run that began writing the folder and never finished (a kill part-way)
    begin_output_set(other, ["estimate.tum", "truth.tum", "leds.json"])
    with pytest.raises(ValueError, match="did not finish"):
        check_output_set(other / "truth.tum")
    assert cli.main(["simulate", "--duration", "0.2", "--leds", str(other / "leds.json")]) == 2
    assert "did not finish" in capsys.readouterr().err


def test_a_run_killed_while_writing_out_leaves_files_that_are_refused_and_cleaned_next_time(tmp_path):
    # Defect: a kill left a new estimate.tum beside an old truth.tum or leds.json (25 of 52
    # kills) and orphaned temporary files (5 of 52). Kill a long run once it is writing.
    out = tmp_path / "run"
    assert _cli(["simulate", "--path", "slow", "--duration", "0.5", "--out", str(out)], tmp_path).returncode == 0
    proc = subprocess.Popen([sys.executable, "-m", "hiball.cli", "simulate", "--path", "walk", "--duration", "600", "--out", str(out)], cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 90
        while not list(out.glob(".estimate.tum.tmp-*")):
            assert time.monotonic() < deadline and proc.poll() is None, "the run never started writing"
            time.sleep(0.05)
        time.sleep(0.3)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    assert list(out.glob(".estimate.tum.tmp-*")), "the kill left the temporary (as a kill does)"
    r = _cli(["analyze", str(out / "estimate.tum"), str(out / "truth.tum")], tmp_path)
    assert r.returncode == 2 and "did not finish" in r.stderr, r.stderr
    # the next run removes what the killed one left and completes the set
    assert _cli(["simulate", "--path", "slow", "--duration", "0.5", "--out", str(out)], tmp_path).returncode == 0
    assert not list(out.glob(".*.tmp-*"))
    assert _cli(["analyze", str(out / "estimate.tum"), str(out / "truth.tum")], tmp_path).returncode == 0
    assert json.loads((out / MANIFEST).read_text())["complete"] is True


def test_every_written_file_of_out_carries_a_checksum(tmp_path, capsys):
    out = tmp_path / "run"
    assert cli.main(["simulate", "--path", "slow", "--duration", "0.5", "--out", str(out), "--json"]) == 0
    for name in ("estimate.tum", "truth.tum"):
        assert (out / name).read_text().splitlines()[-1].startswith("# hiball-checksum: crc32c:")
    assert "checksum" in json.loads((out / "leds.json").read_text())
    assert _hiball.json_check(_hiball.json_seal('{"a": 1}', "x"), "x", "file") is True
