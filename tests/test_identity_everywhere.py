"""Files know what they belong to: the demo's JSON and plots, the lab's picture and the report
record the ceiling's layout digest, the simulated seed, the software and the units."""

from __future__ import annotations

import json

from PIL import Image

from hiball import _hiball, cli
from hiball.ceiling import Ceiling


def _digest() -> str:
    return str(json.loads(_hiball.identity_for_ceiling(Ceiling.unc_default(), 1))["layout_digest"])


def _png_identity(path: str) -> dict:
    info = Image.open(path).info
    assert info["Software"].startswith("hiball "), info
    assert info["Description"].startswith("identity: "), info
    return json.loads(info["Description"][len("identity: "):])


def test_the_demo_json_and_plots_say_what_they_belong_to(tmp_path, capsys):
    out = tmp_path / "demo"
    assert cli.main(["demo", "--paths", "stationary", "--duration", "1.5", "--seed", "3", "--out", str(out)]) == 0
    capsys.readouterr()
    doc = json.loads((out / "demo.json").read_text())
    assert doc["identity"]["layout_digest"] == _digest() and doc["identity"]["sim_seed"] == 3
    pngs = sorted(out.glob("*.png"))
    assert pngs
    for p in pngs:
        ident = _png_identity(str(p))
        assert ident["layout_digest"] == _digest() and ident["sim_seed"] == 3 and "metres" in ident["units"]


def test_the_lab_picture_says_what_it_belongs_to(tmp_path, capsys):
    png = tmp_path / "lab.png"
    assert cli.main(["lab", "--png", str(png), "--seed", "2"]) == 0
    capsys.readouterr()
    ident = _png_identity(str(png))
    assert ident["layout_digest"] == _digest() and ident["sim_seed"] == 2


def test_the_noise_plot_belongs_to_what_its_estimate_file_belongs_to(tmp_path, capsys):
    out = tmp_path / "run"
    assert cli.main(["simulate", "--path", "stationary", "--duration", "2", "--seed", "4", "--out", str(out)]) == 0
    capsys.readouterr()
    png = tmp_path / "psd.png"
    assert cli.main(["analyze", str(out / "estimate.tum"), "--plot", str(png)]) == 0
    capsys.readouterr()
    ident = _png_identity(str(png))
    assert ident["layout_digest"] == _digest() and ident["sim_seed"] == 4


def test_the_demo_summary_says_what_it_belongs_to(tmp_path, capsys):
    out = tmp_path / "demo"
    assert cli.main(["demo", "--paths", "stationary", "--duration", "1.5", "--seed", "3", "--out", str(out)]) == 0
    capsys.readouterr()
    text = (out / "summary.md").read_text()
    line = next(l for l in text.splitlines() if l.startswith("<!-- identity: "))
    assert json.loads(line[len("<!-- identity: "):-len(" -->")])["layout_digest"] == _digest()
