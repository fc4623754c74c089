"""``--layout FILE.toml`` on every command that simulates a lab (``demo``, ``report``, ``tune``,
``calibrate``, ``coupon``, ``cib-device``): each builds what it simulates on that ceiling; a
device run says how long it actually ran when that is not the ``--duration`` asked.

The site's refusals of ``--path``, ``--balls`` and ``--layout`` and a bad layout file are rows of
the contract table (``tests/test_cli_contract.py``)."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from hiball import _hiball, cli
from hiball.ceiling import Ceiling

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "crates" / "hiball-models" / "data"
#: A shipped layout other than the built-in lab (6 x 8 panels, 1,536 LEDs).
RECTANGLE = DATA / "rectangle.toml"
HIBALL = [sys.executable, "-m", "hiball.cli"]


def digest(path: Path) -> str:
    return _hiball.layout_digest(Ceiling.from_file(str(path)))


UNC_DIGEST = _hiball.layout_digest(Ceiling.unc_default())


def run_cli(args: list[str], cwd: Path, timeout: float = 180) -> subprocess.CompletedProcess[str]:
    r = subprocess.run(HIBALL + args, cwd=cwd, capture_output=True, text=True, timeout=timeout)
    assert "Traceback" not in r.stderr, r.stderr
    return r


def test_demo_runs_on_the_layouts_ceiling(tmp_path):
    r = run_cli(["demo", "--layout", str(RECTANGLE), "--paths", "stationary", "--duration", "0.5", "--out", "d", "--json"], tmp_path)
    assert r.returncode == 0, r.stderr
    report = json.loads((tmp_path / "d" / "demo.json").read_text())
    config = report["paths"]["stationary"]["config"]
    assert digest(RECTANGLE) != UNC_DIGEST
    assert config["layout_digest"] == digest(RECTANGLE)
    assert config["ceiling"] == "rectangle 6x8"
    assert "rectangle.toml" in (tmp_path / "d" / "summary.md").read_text().splitlines()[0]


def test_report_runs_every_part_on_the_layouts_ceiling(tmp_path):
    r = run_cli(["report", "--layout", str(RECTANGLE), "--duration", "0.5", "--no-coupon", "--grid-step", "1.0", "--out", "r", "--json"], tmp_path)
    assert r.returncode == 0, r.stderr
    data = json.loads((tmp_path / "r" / "report.json").read_text())
    assert data["ceiling"]["layout_digest"] == digest(RECTANGLE)
    for name in ("walk", "stationary"):
        assert data["paths"][name]["config"]["layout_digest"] == digest(RECTANGLE), name
    # The LED convergence run steps a lab of its own: on the rectangle, it learns fewer than
    # the UNC lab's 3,008 LEDs can hold.
    assert max(data["led_convergence"]["measured"]) <= len(Ceiling.from_file(str(RECTANGLE)))


def test_tune_trains_and_holds_out_on_the_layout_in_its_workers_and_records_it(tmp_path):
    from hiball import tune

    r = run_cli(
        ["tune", "--layout", str(RECTANGLE), "--max-evals", "2", "--duration", "0.5", "--seeds", "1", "--paths", "stationary",
         "--holdout", "stationary", "--holdout-seeds", "2", "--workers", "1", "--out", "t.json", "--no-progress", "--json"],
        tmp_path,
    )
    assert r.returncode == 0, r.stderr
    doc = json.loads((tmp_path / "t.json").read_text())
    assert doc["identity"]["layout_digest"] == digest(RECTANGLE)
    assert doc["identity"]["ceiling"] == "rectangle 6x8"
    assert "sim_seed" not in doc["identity"]  # the runs span several seeds
    assert tune.load_tuning(tmp_path / "t.json")  # still a tuning file simulate loads
    # The scores came from the worker threads; the same runs here, on the rectangle and on the
    # built-in lab, say which ceiling the workers used.
    frag = tune.tracker_fragment(doc["x0_log10"])
    text = RECTANGLE.read_text()
    on_rect = tune.evaluate(["stationary"], 0.5, [1], frag, layout_toml=text)[0]
    on_unc = tune.evaluate(["stationary"], 0.5, [1], frag)[0]
    assert on_rect != on_unc
    assert doc["before"]["training"] == pytest.approx(on_rect, rel=1e-12)
    held_rect = tune.evaluate(["stationary"], 0.5, [2], frag, layout_toml=text)[0]
    assert held_rect != tune.evaluate(["stationary"], 0.5, [2], frag)[0]
    assert doc["before"]["holdout"] == pytest.approx(held_rect, rel=1e-12)
    # Used on another ceiling, the tuning says whose it is; on its own, nothing.
    r = run_cli(["simulate", "--duration", "0.3", "--tuning", "t.json", "--json"], tmp_path)
    assert r.returncode == 0, r.stderr
    assert "t.json: this tuning was made on the ceiling 'rectangle 6x8'" in r.stderr and "'UNC HiBall lab'" in r.stderr, r.stderr
    r = run_cli(["simulate", "--duration", "0.3", "--tuning", "t.json", "--layout", str(RECTANGLE), "--json"], tmp_path)
    assert r.returncode == 0 and "this tuning was made" not in r.stderr, r.stderr


def test_tune_without_a_layout_records_the_built_in_lab(tmp_path):
    from hiball import tune

    result = tune.tune(["stationary"], 0.5, [1], max_evals=1, workers=1)
    assert result["identity"]["layout_digest"] == UNC_DIGEST and result["layout"] is None


def test_calibrate_builds_its_lab_on_the_layout(tmp_path, monkeypatch, capsys):
    from hiball import lab as lab_mod

    built: list[Any] = []
    real = lab_mod.build_lab

    def spy(*args: Any, **kw: Any) -> Any:
        built.append(kw.get("ceiling"))
        return real(*args, **kw)

    monkeypatch.setattr(lab_mod, "build_lab", spy)
    out = tmp_path / "cam.json"
    code = cli.main(["calibrate", "--layout", str(RECTANGLE), "--out", str(out), "--repeats", "1", "--spacing-arcmin", "60", "--no-progress", "--json"])
    assert code == 0, capsys.readouterr().err
    assert built and all(c is not None and _hiball.layout_digest(c) == digest(RECTANGLE) for c in built)
    # The camera file belongs to the unit, which has no ceiling.
    ident = json.loads(out.read_text())["identity"]
    assert ident["ball_unit"] == _hiball.simulated_unit(1, 0) and "layout_digest" not in ident
    assert json.loads(capsys.readouterr().out)["layout"] == str(RECTANGLE)


def test_coupon_runs_on_the_layouts_ceiling(monkeypatch, capsys):
    from hiball import probe

    calls: list[dict[str, Any]] = []

    def fake_run_coupon(**kw: Any) -> dict[str, Any]:
        # The session itself (58 simulated seconds) is hiball.probe's to test; here: what it gets.
        calls.append(kw)
        return {"stood_in": True}

    monkeypatch.setattr(probe, "run_coupon", fake_run_coupon)
    assert cli.main(["coupon", "--layout", str(RECTANGLE), "--json"]) == 0
    assert cli.main(["coupon", "--json"]) == 0
    assert _hiball.layout_digest(calls[0]["ceiling"]) == digest(RECTANGLE)
    assert calls[1].get("ceiling") is None  # without --layout: run_coupon's default, the built-in lab
    capsys.readouterr()


# --- devices -------------------------------------------------------------------------------------


def start_device(args: list[str], cwd: Path) -> tuple[subprocess.Popen[str], int, str]:
    """A ``hiball cib-device`` on a free port: the process, its port and its start-up line."""
    p = subprocess.Popen(HIBALL + ["cib-device", "--listen", "127.0.0.1:0", *args], cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert p.stderr is not None
    line = p.stderr.readline()
    m = re.search(r"listening on 127\.0\.0\.1:(\d+)", line)
    if not m:
        p.kill()
        raise AssertionError(f"no start-up line: {line!r} {p.communicate()[1]!r}")
    return p, int(m.group(1)), line


def stop(p: subprocess.Popen[str]) -> str:
    p.terminate()
    try:
        out, _ = p.communicate(timeout=30)
    finally:
        if p.poll() is None:
            p.kill()
    return out


@pytest.fixture(scope="module")
def camera_file(tmp_path_factory) -> Path:
    """Seed 1's ball 0, calibrated coarsely (a second): a board's HiBall needs one."""
    d = tmp_path_factory.mktemp("cam")
    r = run_cli(["calibrate", "--out", "cam.json", "--repeats", "1", "--spacing-arcmin", "60", "--no-progress"], d)
    assert r.returncode == 0, r.stderr
    return d / "cam.json"


def test_cib_device_simulates_the_layouts_ceiling(tmp_path, camera_file):
    p, port, line = start_device(["--layout", str(RECTANGLE), "--duration", "5"], tmp_path)
    try:
        assert "'rectangle 6x8'" in line, line
        # A host that knows the built-in lab is told the board drives the rectangle's LEDs.
        r = run_cli(["simulate", "--device", f"tcp://127.0.0.1:{port}", "--duration", "0.3", "--camera-file", str(camera_file)], tmp_path)
        assert r.returncode == 2
        assert f"drives {len(Ceiling.from_file(str(RECTANGLE)))} LEDs" in r.stderr, r.stderr
    finally:
        stop(p)


def test_a_device_run_says_how_long_it_ran(tmp_path, camera_file):
    """Over TCP the run's duration is its first to last estimate in device time. It is the
    ``--duration`` asked, unless an acquisition under way at that time runs on to its end
    (budget 0.5 s): then the line says so."""
    # The built-in lab: the ball is found at once, and the run is the 0.3 s asked.
    p, port, _ = start_device(["--path", "stationary", "--duration", "5"], tmp_path)
    try:
        r = run_cli(["simulate", "--device", f"tcp://127.0.0.1:{port}", "--duration", "0.3", "--camera-file", str(camera_file)], tmp_path)
    finally:
        stop(p)
    assert r.returncode == 0, r.stderr
    line = next(ln for ln in r.stdout.splitlines() if ln.startswith("estimates"))
    assert " over 0.300 s of device time," in line and "asked" not in line, line
    # A board whose ceiling is not the one the host knows (the same 3,008 LEDs, the storage room
    # in another corner): acquisition never finds a pose, and its attempt runs past 0.3 s.
    moved = tmp_path / "moved.toml"
    text = (DATA / "unc_lab.toml").read_text()
    assert "{ column = 5, row = 6," in text
    moved.write_text(text.replace("{ column = 5, row = 6,", "{ column = 0, row = 0,"))
    assert len(Ceiling.from_file(str(moved))) == len(Ceiling.unc_default()) and digest(moved) != UNC_DIGEST
    p, port, _ = start_device(["--layout", str(moved), "--path", "stationary", "--duration", "5"], tmp_path)
    try:
        r = run_cli(["simulate", "--device", f"tcp://127.0.0.1:{port}", "--duration", "0.3", "--camera-file", str(camera_file), "--json"], tmp_path)
        r2 = run_cli(["simulate", "--device", f"tcp://127.0.0.1:{port}", "--duration", "0.3", "--camera-file", str(camera_file)], tmp_path)
        served = run_cli(["serve", "--device", f"tcp://127.0.0.1:{port}", "--duration", "0.3", "--camera-file", str(camera_file), "--vrpn-port", "0", "--no-viewer"], tmp_path)
    finally:
        stop(p)
    assert r.returncode == 0 and r2.returncode == 0, r.stderr + r2.stderr
    s = json.loads(r.stdout)
    assert s["acquisitions_locked"] == 0 and s["duration_requested_s"] == 0.3
    assert s["duration_s"] > 0.3 + 0.1, s["duration_s"]
    line = next(ln for ln in r2.stdout.splitlines() if ln.startswith("estimates"))
    m = re.search(r" over (\d+\.\d+) s of device time \(asked 0\.3 s: an acquisition under way then ran on until it ended\)", line)
    assert m and float(m.group(1)) > 0.4, line
    # serve says the same of its session.
    assert served.returncode == 0, served.stderr
    assert re.search(r"^served 0\.\d\d s \(asked 0\.3 s: an acquisition under way then ran on until it ended\)", served.stdout, flags=re.M), served.stdout


def test_the_layout_files_these_tests_use_exist():
    assert (DATA / "rectangle.toml").is_file(), DATA
