"""The README's Python example runs as written, so the README cannot lie."""

import re
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"


def test_readme_python_blocks_run():
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
    assert blocks, "the README has a Python example"
    for code in blocks:
        exec(compile(code, str(README), "exec"), {})


def test_readme_has_exactly_the_two_setup_commands():
    text = README.read_text()
    sh = re.findall(r"```sh\n(.*?)```", text, flags=re.S)
    assert len(sh) == 1
    lines = [ln for ln in sh[0].splitlines() if ln.strip()]
    assert len(lines) == 2
    assert lines[1].split()[0] == "scripts/test"
    # A Debian system Python refuses `pip install` outside a virtual environment.
    first = lines[0].split("#")[0].split("&&")
    assert [c.strip() for c in first] == ["python3 -m venv .venv", ". .venv/bin/activate", "pip install .", "hiball demo"]
    ci = (README.parent / ".ci" / "run").read_text()
    assert "exec scripts/test" in ci
