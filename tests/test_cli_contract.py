"""The command line's contract, for every sub-command, as one table (see :mod:`hiball.cli`):

- a bad argument, input file or output folder fails before any work starts: exit status 2 and
  exactly one line on stderr, ``hiball CMD: error: …``, naming the option or file and what is
  wrong, with nothing written;
- Ctrl-C (SIGINT to the process) ends it with one line and exit status 130 (the servers, which
  Ctrl-C is the way to stop, print their summary and exit 0), never a traceback;
- a closed pipe on stdout ends it quietly;
- every option the README mentions exists.

Each case runs ``python -m hiball.cli`` as a child process.
"""

from __future__ import annotations

import argparse
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from hiball import cli

ROOT = Path(__file__).resolve().parents[1]

#: Every sub-command's name as typed.
COMMAND_NAMES = [c.replace("_", "-") for c in cli.COMMANDS]


def _files(tmp: Path) -> dict[str, str]:
    """Inputs the bad-input cases refer to, written into ``tmp``."""
    (tmp / "bad.tum").write_text("0 1 2 3 0 0 0\n")  # 7 fields
    (tmp / "one.tum").write_text("0 1 1 1.5 0 0 0 1\n")
    (tmp / "dup.tum").write_text("0 1 1 1.5 0 0 0 1\n0.5 1 1 1.5 0 0 0 1\n0.5 1 1 1.6 0 0 0 1\n1 1 1 1.5 0 0 0 1\n")
    (tmp / "afile").write_text("not a folder\n")
    (tmp / "existing.mcap").write_bytes(b"an earlier recording")
    (tmp / "bad.toml").write_text('version = 1\nname = "bad"\nheight_m = "high"\n')  # line 3: not a number
    (tmp / "sub").mkdir()
    return {"tmp": str(tmp)}


#: (sub-command, arguments, what the one error line must contain). Paths are relative to the
#: case's working folder, which holds only the files of :func:`_files`.
BAD_INPUT = [
    ("lab", ["--seed", "-1"], ["--seed", "-1"]),
    ("lab", ["--png", "nodir/x.png"], ["--png", "nodir"]),
    ("lab", ["--layout", "missing.toml"], ["--layout", "missing.toml"]),
    ("lab", ["--grid-step", "nan"], ["--grid-step"]),
    ("simulate", ["--out", "afile"], ["--out", "afile", "not a folder"]),
    ("simulate", ["--out", "nodir/run"], ["--out", "nodir"]),
    ("simulate", ["--leds", "missing.json"], ["--leds", "missing.json"]),
    ("simulate", ["--tuning", "missing.json"], ["--tuning", "missing.json"]),
    ("simulate", ["--layout", "missing.toml"], ["--layout", "missing.toml"]),
    ("simulate", ["--path", "missing.tum"], ["missing.tum", "no such motion file"]),
    ("simulate", ["--path", "bad.tum"], ["bad.tum:1", "8 fields"]),
    ("simulate", ["--path", "one.tum"], ["one.tum", "one pose"]),
    ("simulate", ["--path", "dup.tum"], ["dup.tum:3", "repeats the timestamp of line 2"]),
    ("simulate", ["--duration", "0"], ["--duration", "> 0"]),
    ("simulate", ["--seed", "-1"], ["--seed"]),
    ("demo", ["--out", "nodir/demo"], ["--out", "nodir"]),
    ("demo", ["--out", "afile"], ["--out", "afile"]),
    ("demo", ["--paths", "nowhere"], ["--paths", "nowhere"]),
    ("serve", ["--record", "nodir/r.mcap", "--vrpn-port", "0", "--http-port", "0"], ["--record", "nodir"]),
    ("serve", ["--record", "existing.mcap", "--vrpn-port", "0", "--http-port", "0"], ["--record", "existing.mcap", "exists"]),
    ("serve", ["--layout", "missing.toml"], ["--layout", "missing.toml"]),
    ("serve", ["--vrpn-port", "70000"], ["--vrpn-port"]),
    ("serve", ["--device", "tcp://127.0.0.1:9", "--vrpn-port", "0", "--http-port", "0"], ["--device", "--site", "--camera-file"]),
    ("serve", ["--site", "missing", "--vrpn-port", "0", "--http-port", "0"], ["missing"]),
    ("replay", ["missing.mcap"], ["missing.mcap"]),
    ("simulate", ["--record", "existing.mcap"], ["--record", "existing.mcap", "exists"]),
    ("simulate", ["--record", "nodir/r.mcap"], ["--record", "nodir"]),
    ("survey", ["missing.mcap", "--out", "leds.json"], ["missing.mcap"]),
    ("survey", ["existing.mcap", "--out", "nodir/leds.json"], ["--out", "nodir"]),
    ("survey", ["existing.mcap", "--out", "leds.json"], ["existing.mcap", "not an MCAP file"]),
    ("smooth", ["missing.mcap", "--out", "s.tum"], ["missing.mcap"]),
    ("smooth", ["existing.mcap", "--out", "s.tum"], ["existing.mcap", "not an MCAP file"]),
    ("survey", ["existing.mcap", "--out", "leds.json", "--knot-rate-hz", "nan"], ["--knot-rate-hz", "finite number > 0"]),
    ("smooth", ["existing.mcap", "--out", "s.tum", "--knot-rate-hz", "-1"], ["--knot-rate-hz", "finite number > 0"]),
    ("site", ["show", "missing"], ["missing", "does not exist"]),
    ("site", ["init", "afile"], ["afile", "not a directory"]),
    ("cib-device", ["--site", "missing"], ["missing"]),
    ("cib-device", ["--fault-rate", "2"], ["--fault-rate"]),
    ("calibrate", ["--out", "nodir/cam.json"], ["--out", "nodir"]),
    ("calibrate", ["--out", "sub"], ["--out", "sub", "is a folder"]),
    ("tune", ["--out", "nodir/t.json"], ["--out", "nodir"]),
    ("tune", ["--out", "t.json", "--workers", "0"], ["--workers", "at least 1"]),
    ("tune", ["--out", "t.json", "--workers", "-1"], ["--workers", "at least 1"]),
    ("tune", ["--out", "t.json", "--paths", "bad.tum"], ["bad.tum:1", "8 fields"]),
    ("tune", ["--out", "t.json", "--holdout", "bad.tum"], ["bad.tum:1", "8 fields"]),
    ("tune", ["--out", "t.json", "--holdout", "missing.tum"], ["missing.tum"]),
    ("analyze", ["missing.tum"], ["missing.tum", "no such file"]),
    ("analyze", ["bad.tum"], ["bad.tum:1", "8 fields"]),
    ("analyze", ["dup.tum"], ["dup.tum:3"]),
    ("analyze", ["one.tum"], ["one.tum: ", "at least 16"]),
    ("analyze", ["one.tum", "--plot", "nodir/psd.png"], ["--plot", "nodir"]),
    ("coupon", ["--leds", "missing.json"], ["--leds", "missing.json"]),
    ("report", ["--out", "afile"], ["--out", "afile"]),
    ("report", ["--out", "nodir/r"], ["--out", "nodir"]),
    # --layout, on every command that simulates a lab: a missing file, and a malformed one.
    ("demo", ["--layout", "missing.toml"], ["--layout", "missing.toml"]),
    ("demo", ["--layout", "bad.toml", "--out", "demo-out"], ["--layout", "bad.toml:3"]),
    ("report", ["--out", "r", "--layout", "missing.toml"], ["--layout", "missing.toml"]),
    ("report", ["--out", "r", "--layout", "bad.toml"], ["--layout", "bad.toml:3"]),
    ("tune", ["--out", "t.json", "--layout", "missing.toml"], ["--layout", "missing.toml"]),
    ("tune", ["--out", "t.json", "--layout", "bad.toml"], ["--layout", "bad.toml:3"]),
    ("calibrate", ["--out", "cam.json", "--layout", "missing.toml"], ["--layout", "missing.toml"]),
    ("calibrate", ["--out", "cam.json", "--layout", "bad.toml"], ["--layout", "bad.toml:3"]),
    ("coupon", ["--layout", "missing.toml"], ["--layout", "missing.toml"]),
    ("coupon", ["--layout", "bad.toml"], ["--layout", "bad.toml:3"]),
    ("cib-device", ["--layout", "missing.toml"], ["--layout", "missing.toml"]),
    ("cib-device", ["--layout", "bad.toml"], ["--layout", "bad.toml:3"]),
    ("simulate", ["--layout", "bad.toml"], ["--layout", "bad.toml:3"]),
    ("serve", ["--layout", "bad.toml", "--vrpn-port", "0", "--http-port", "0"], ["--layout", "bad.toml:3"]),
    # With --site, the site's file names the balls, their paths and the ceiling.
    ("serve", ["--site", "missing", "--path", "walk", "--vrpn-port", "0", "--http-port", "0"], ["--path", "site.toml", "leave --path out with --site"]),
    ("serve", ["--site", "missing", "--balls", "2", "--vrpn-port", "0", "--http-port", "0"], ["--balls", "leave --balls out with --site"]),
    ("serve", ["--site", "missing", "--layout", "bad.toml", "--vrpn-port", "0", "--http-port", "0"], ["--layout", "leave --layout out with --site"]),
    ("simulate", ["--site", "missing", "--layout", "bad.toml"], ["--layout", "leave --layout out with --site"]),
    ("cib-device", ["--site", "missing", "--path", "walk"], ["--path", "leave --path out with --site"]),
    ("cib-device", ["--site", "missing", "--layout", "bad.toml"], ["--layout", "leave --layout out with --site"]),
]

#: (sub-command, arguments that start long work, exit statuses allowed on Ctrl-C).
INTERRUPT = [
    ("simulate", ["--path", "walk", "--duration", "600"], (130,)),
    ("demo", ["--duration", "600", "--out", "demo-out"], (130,)),
    ("serve", ["--duration", "600", "--vrpn-port", "0", "--http-port", "0"], (0, 130)),
    ("cib-device", [], (0, 130)),
    ("calibrate", ["--out", "cam.json", "--repeats", "1000"], (130,)),
    ("tune", ["--out", "t.json", "--paths", "walk", "--seeds", "1", "--duration", "600", "--workers", "1"], (130,)),
    ("coupon", [], (130,)),
    ("report", ["--out", "report-out", "--duration", "600"], (130,)),
    ("site", ["init", "site-out", "--balls", "4", "--seed", "4242"], (130,)),
]
#: Sub-commands not interrupted above, and why.
NOT_INTERRUPTED = {
    "replay": "needs a recording; it re-runs the filter in one call, as simulate does",
    "survey": "needs a recording; one call into the core on a helper thread (as simulate's), abandoned at once on Ctrl-C",
    "smooth": "needs a recording; one call into the core on a helper thread (as simulate's), abandoned at once on Ctrl-C",
    "analyze": "finishes in well under a second on any file this test can write",
    "lab": "its longest work, the finest coverage grid, takes about a second",
}

#: (sub-command, arguments) whose stdout goes to a pipe closed before they write.
CLOSED_PIPE = [
    ("lab", ["--json"]),
    ("lab", []),
    ("simulate", ["--scenario", "list"]),
    ("simulate", ["--duration", "0.5", "--json"]),
]


def _run(args: list[str], cwd: Path, **kw) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "hiball.cli", *args], cwd=cwd, capture_output=True, text=True, timeout=120, **kw)


def _one_error_line(cmd: str, stderr: str) -> str:
    lines = stderr.splitlines()
    assert len(lines) == 1, f"expected exactly one line on stderr, got:\n{stderr}"
    assert lines[0].startswith(f"hiball {cmd}: error: "), lines[0]
    return lines[0]


def test_every_command_is_in_the_tables():
    covered = {c for c, _, _ in BAD_INPUT}
    assert covered == set(COMMAND_NAMES)
    assert {c for c, _, _ in INTERRUPT} | set(NOT_INTERRUPTED) == set(COMMAND_NAMES)


@pytest.mark.parametrize("cmd,args,expect", BAD_INPUT, ids=[f"{c} {' '.join(a)}" for c, a, _ in BAD_INPUT])
def test_bad_input_is_one_line_exit_2_before_any_work(tmp_path, cmd, args, expect):
    _files(tmp_path)
    before = sorted(p.name for p in tmp_path.rglob("*"))
    r = _run([cmd, *args], tmp_path)
    assert r.returncode == 2, (r.returncode, r.stderr)
    line = _one_error_line(cmd, r.stderr)
    for text in expect:
        assert text in line, (text, line)
    assert "Traceback" not in r.stderr + r.stdout
    assert r.stdout == ""
    assert sorted(p.name for p in tmp_path.rglob("*")) == before, "nothing may be written"


def test_usage_errors_are_one_line_too(tmp_path):
    r = _run([], tmp_path)
    assert r.returncode == 2
    assert r.stderr.splitlines() == [r.stderr.strip()] and r.stderr.startswith("hiball: error: ")
    r = _run(["simulate", "--no-such-option"], tmp_path)
    assert r.returncode == 2 and "--no-such-option" in _one_error_line("simulate", r.stderr)


def _wait_until_working(proc: subprocess.Popen, seconds: float) -> None:
    """Wait until the child has loaded the package's compiled core (after that, everything runs
    under the command line's handlers), then ``seconds`` more for it to start its work; it must
    still be running."""
    maps = Path(f"/proc/{proc.pid}/maps")
    deadline = time.monotonic() + 120
    while maps.exists() and "_hiball" not in maps.read_text(errors="replace"):
        assert proc.poll() is None, f"exited early: {proc.returncode}"
        assert time.monotonic() < deadline, "the child never loaded hiball"
        time.sleep(0.05)
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        assert proc.poll() is None, f"exited early: {proc.returncode}"
        time.sleep(0.1)


@pytest.mark.parametrize("cmd,args,statuses", INTERRUPT, ids=[c for c, _, _ in INTERRUPT])
def test_ctrl_c_is_one_line_and_exit_130(tmp_path, cmd, args, statuses):
    proc = subprocess.Popen([sys.executable, "-m", "hiball.cli", cmd, *args], cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        _wait_until_working(proc, 2.5)
        sent = time.monotonic()
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=60)
        took = time.monotonic() - sent
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert "Traceback" not in err + out, err
    assert proc.returncode in statuses, (proc.returncode, err)
    if proc.returncode == 130:
        assert err.splitlines()[-1] == f"hiball {cmd}: interrupted", err
    # Prompt: the work asked for takes minutes; the interrupt must not wait for it.
    assert took < 30, took
    if cmd == "demo":
        assert not (tmp_path / "demo-out").exists(), "an interrupted demo leaves no empty folder"
    if cmd == "report":
        assert not (tmp_path / "report-out").exists()
    if cmd == "site":
        assert not (tmp_path / "site-out").exists(), "an interrupted site init makes no site"


@pytest.mark.parametrize("cmd,args", CLOSED_PIPE, ids=[f"{c} {' '.join(a)}" for c, a in CLOSED_PIPE])
def test_closed_pipe_exits_quietly(tmp_path, cmd, args):
    read_end, write_end = os.pipe()
    os.close(read_end)  # the reader is gone before the command writes a byte
    try:
        r = subprocess.run([sys.executable, "-m", "hiball.cli", cmd, *args], cwd=tmp_path, stdout=write_end, stderr=subprocess.PIPE, text=True, timeout=120)
    finally:
        os.close(write_end)
    assert r.stderr == "", r.stderr
    assert r.returncode == cli.EXIT_BROKEN_PIPE


def _readme_mentions() -> list[tuple[str, str]]:
    """Every ``(command, --option)`` in a ``hiball …`` code span or block of the README."""
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    spans = re.findall(r"`([^`\n]*)`", text) + re.findall(r"^(hiball [^\n]*)$", text, flags=re.M)
    found = []
    for span in spans:
        for part in re.split(r"&&|;|\|(?=\s*hiball)", span):
            m = re.match(r"\s*hiball ([a-z][a-z-]*)\b(.*)", part)
            if m:
                found += [(m.group(1), opt) for opt in re.findall(r"(?<![\w-])(--[a-z][a-z0-9-]*)", m.group(2))]
    return sorted(set(found))


def _parser_options() -> dict[str, set[str]]:
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")

    def options(p: argparse.ArgumentParser) -> set[str]:
        # A command's options and those of its own sub-commands (``site init --seed``).
        found = {s for a in p._actions for s in a.option_strings}
        for a in p._actions:
            if a.__class__.__name__ == "_SubParsersAction":
                for q in a.choices.values():
                    found |= options(q)
        return found

    return {name: options(p) for name, p in sub.choices.items()}


def test_every_option_the_readme_mentions_exists():
    mentions = _readme_mentions()
    assert len(mentions) > 20, mentions  # the command table was found and parsed
    options = _parser_options()
    missing = [f"hiball {c} {o}" for c, o in mentions if c not in options or o not in options[c]]
    assert not missing, missing


def test_readme_commands_are_all_real_commands():
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    named = set(re.findall(r"\|\s*`hiball ([a-z][a-z-]*)", text))
    assert named == set(COMMAND_NAMES), named ^ set(COMMAND_NAMES)


def test_user_facing_text_describes_the_software_not_how_it_was_made():
    import pydoc

    import hiball

    texts = {name: (ROOT / name).read_text(encoding="utf-8") for name in ("README.md", "ARCHITECTURE.md")}
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    texts.update({f"hiball {n} --help": p.format_help() for n, p in sub.choices.items()})
    texts["hiball --help"] = parser.format_help()
    modules = ["hiball", "hiball._hiball"] + [f"hiball.{m}" for m in hiball.__all__ if m[0].islower()]
    modules += ["hiball.calibrate", "hiball.tune", "hiball.analysis", "hiball.probe", "hiball.report", "hiball.record", "hiball.metrics", "hiball.cib"]
    for m in modules:
        texts[f"help({m})"] = pydoc.render_doc(m, renderer=pydoc.plaintext)
    pattern = re.compile(r"\b(issue|session)s? #?\d", re.I)
    found = {where: sorted(set(pattern.findall(t))) for where, t in texts.items() if pattern.search(t)}
    assert not found, {w: [m.group(0) for m in pattern.finditer(texts[w])][:3] for w in found}
