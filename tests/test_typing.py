"""The Python API is typed: ``mypy --strict`` passes on the package and on the README's example
(extracted as ``tests/test_readme.py`` runs it), so an editor's completions and a notebook's
type checks are right. ``scripts/test`` runs the same check on the package first; both use the
repository's ``.mypy_cache``, so the second run is quick."""

import os
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _mypy(*args: str, cwd: Path = ROOT) -> subprocess.CompletedProcess:
    env = dict(os.environ, MYPYPATH=str(ROOT / "python"))
    return subprocess.run(
        [sys.executable, "-m", "mypy", "--strict", "--cache-dir", str(ROOT / ".mypy_cache"), *args],
        cwd=cwd, env=env, capture_output=True, text=True, timeout=600,
    )


def test_mypy_strict_passes_on_the_package():
    r = _mypy("python/hiball")
    assert r.returncode == 0, f"mypy --strict python/hiball:\n{r.stdout}{r.stderr}"


def test_mypy_strict_passes_on_the_readme_example(tmp_path):
    blocks = re.findall(r"```python\n(.*?)```", (ROOT / "README.md").read_text(), flags=re.S)
    assert blocks, "the README has a Python example"
    example = tmp_path / "readme_example.py"
    example.write_text("\n".join(blocks))
    # Run from the temporary folder so the example is checked as a user's script would be,
    # against the package found through MYPYPATH (the source tree) rather than as part of it.
    r = _mypy(str(example), cwd=tmp_path)
    assert r.returncode == 0, f"mypy --strict on the README's example:\n{r.stdout}{r.stderr}"


def test_mypy_catches_a_wrong_use_of_a_result(tmp_path):
    """The check has teeth: a misspelt key of a run and a string where a number belongs fail."""
    bad = tmp_path / "bad.py"
    bad.write_text(
        "from hiball import lab\n"
        "the_lab, _ = lab.build_lab(path='walk', duration_s=2.0, seed=1)\n"
        "run = lab.simulate(the_lab, duration_s=2.0)\n"
        "print(run['postion_m'])\n"
        "the_lab.wait('soon')\n"
    )
    r = _mypy(str(bad), cwd=tmp_path)
    assert r.returncode == 1, r.stdout + r.stderr
    assert 'has no key "postion_m"' in r.stdout
    assert 'Argument 1 to "wait" of "Lab" has incompatible type "str"; expected "float"' in r.stdout
