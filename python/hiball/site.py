"""Sites: what a real installation keeps on disk, in one directory (parsed and checked in Rust,
``hiball::site``; every key of ``site.toml`` is documented in
``crates/hiball-io/data/example_site.toml``)::

    mysite/
      site.toml             the ceiling layout, the balls and their names, tracker, acquisition,
                            server and LED-store options, ports and host
      layout.toml           the ceiling layout (absent when site.toml says layout = "builtin:unc")
      cameras/NAME.json     each ball's bench calibration (§5.1)
      tuning.json           the tuned filter settings
      leds.json             the learned LED database (§5.4; written while serving)
      leds.history/         the last few maps it replaced
      leds.rejected-*.json  candidates the consistency check found worse, kept aside

:func:`load` validates a site and returns its summary; :func:`init` makes one for the simulated
lab, running the simulated bench calibration for each ball. Every file written records its
identity (:mod:`hiball.identity` in Rust: the ceiling's layout digest, the unit, the simulated
seed, the software version and the units).
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from typing import Any, Callable, Iterable

from . import _hiball
from .fileio import read_text, write_text_atomic

__all__ = ["SITE_FILE", "load", "init", "identity_warnings", "stamp_identity"]

SITE_FILE = "site.toml"
MAX_BALLS = 4


def load(directory: str | os.PathLike[str]) -> dict[str, Any]:
    """Load and check the site in ``directory``; returns its summary (``name``, ``ceiling``,
    ``balls`` with resolved ``camera`` files, ``tuning``, ``tracker`` (the resolved tracker
    configuration), ``acquire``, ``server``, ``leds``, ``simulation``, ``identity``,
    ``warnings``). Raises ``ValueError`` naming the file, line and key, or ``OSError``."""
    summary: dict[str, Any] = json.loads(_hiball.site_load(os.fspath(directory)))
    return summary


def stamp_identity(text: str, identity_json: str, name: str) -> str:
    """``text`` (a JSON object, e.g. a camera model) with its ``identity`` set."""
    return _hiball.identity_stamp(text, identity_json, name)


def identity_warnings(path: str | os.PathLike[str], expected_json: str, what: str) -> list[str]:
    """Check the identity recorded in the JSON file ``path`` against ``expected_json``: raises
    ``ValueError`` when it is for another ceiling; returns the warnings (another unit or seed, or
    no identity at all)."""
    name = os.fspath(path)
    text = read_text(name, what)
    found = _hiball.identity_read(text, name)
    return list(_hiball.identity_check(found, expected_json, name, what))


def _site_toml(name: str, layout: str, seed: int, balls: list[dict[str, str]], tuning: str | None) -> str:
    lines = [
        "# A hiball site (every key: crates/hiball-io/data/example_site.toml).",
        "version = 1",
        f"name = {json.dumps(name)}",
        f"layout = {json.dumps(layout)}",
    ]
    if tuning is not None:
        lines.append(f"tuning = {json.dumps(tuning)}")
    lines += ["", "# The simulated lab this site stands for.", "[simulation]", f"seed = {seed}", ""]
    for b in balls:
        lines += ["[[ball]]", f"name = {json.dumps(b['name'])}", f"unit = {json.dumps(b['unit'])}", f"camera = {json.dumps(b['camera'])}", f"path = {json.dumps(b['path'])}", ""]
    lines += [
        "# Server, LED store, tracker and acquisition options: the defaults unless given here.",
        "[server]",
        "",
        "[leds]",
        "",
    ]
    return "\n".join(lines)


def init(
    directory: str | os.PathLike[str],
    layout: str | os.PathLike[str] | None = None,
    balls: int = 1,
    seed: int = 1,
    force: bool = False,
    bench: Any = None,
    progress: Callable[[Iterable[int]], Iterable[int]] | None = None,
) -> dict[str, Any]:
    """Make a site for the simulated lab in ``directory``: the ceiling (``layout``, a layout
    file, copied in; default the built-in UNC lab), ``balls`` HiBalls (1-4) of the simulated lab
    of ``seed``, each calibrated on the simulated bench (:func:`hiball.calibrate.calibrate`,
    ``bench`` its :class:`~hiball.calibrate.BenchConfig`), the shipped tuning. Refuses a
    non-empty ``directory`` unless ``force``. Everything is built in a temporary directory beside
    it, checked with :func:`load` and then renamed into place, so a failure writes nothing.
    Returns the new site's summary."""
    from . import calibrate as cal
    from . import lab as lab_mod
    from .ball import HiBall

    target = os.path.abspath(os.fspath(directory))
    if not isinstance(balls, int) or not 1 <= balls <= MAX_BALLS:
        raise ValueError(f"--balls {balls!r}: a CIB serves 1 to {MAX_BALLS} HiBalls (§4.3)")
    if not isinstance(seed, int) or not 0 <= seed < 2**64:
        raise ValueError(f"--seed {seed!r} must be an integer in [0, 2^64)")
    if os.path.exists(target) and not os.path.isdir(target):
        raise ValueError(f"{target}: exists and is not a directory")
    if os.path.isdir(target) and os.listdir(target) and not force:
        raise ValueError(f"{target}: the directory is not empty (--force replaces it)")
    parent = os.path.dirname(target)
    if not os.path.isdir(parent):
        raise ValueError(f"{parent}: no such directory")
    ceiling = _hiball.Ceiling.unc_default()
    layout_text = None
    if layout is not None:
        ceiling = _hiball.Ceiling.from_file(os.fspath(layout))  # errors name the file and line
        layout_text = read_text(layout, "layout")
    cfg = bench if bench is not None else cal.BenchConfig()

    work = tempfile.mkdtemp(prefix=f".{os.path.basename(target)}.init-", dir=parent)
    try:
        os.makedirs(os.path.join(work, "cameras"))
        if layout_text is not None:
            write_text_atomic(os.path.join(work, "layout.toml"), layout_text)
        the_lab, _ = lab_mod.build_lab(path=["stationary"] * balls, duration_s=1.0, seed=seed, ceiling=ceiling)
        ball = HiBall.design()
        entries = []
        for i in range(balls):
            name = f"ball{i}"
            unit = _hiball.simulated_unit(seed, i)
            # The bench's noise is seeded as the simulated lab's default camera seeds it, so the
            # site's calibration of ball i is the model `hiball simulate --seed N` uses by default.
            cfg_i = cal.BenchConfig(**dict(cfg._overrides, seed=cal.lab_bench_config(seed, i).seed))
            result = cal.calibrate(the_lab.true_optics(i), cfg_i, ball, progress=progress)
            rel = f"cameras/{name}.json"
            text = stamp_identity(result.model.to_json(), _hiball.identity_for_unit(unit, seed), rel)
            write_text_atomic(os.path.join(work, rel), text)
            entries.append({"name": name, "unit": unit, "camera": rel, "path": "walk"})
        tuning = _hiball.shipped_tuning_json()
        write_text_atomic(os.path.join(work, "tuning.json"), stamp_identity(tuning, _hiball.identity_for_ceiling(ceiling, seed), "tuning.json"))
        toml = _site_toml(os.path.basename(target), "layout.toml" if layout_text is not None else "builtin:unc", seed, entries, "tuning.json")
        write_text_atomic(os.path.join(work, SITE_FILE), toml)
        load(work)  # the new site must load before it replaces anything
        old = None
        if os.path.isdir(target):
            old = tempfile.mkdtemp(prefix=f".{os.path.basename(target)}.old-", dir=parent)
            os.rename(target, os.path.join(old, "site"))
        os.rename(work, target)
        work = ""
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    finally:
        if work:
            shutil.rmtree(work, ignore_errors=True)
    return load(target)
