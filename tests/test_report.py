"""Tests of ``hiball report``: a short report is written, parses as HTML, holds every figure as a
real embedded image and the table of our figures beside the paper's."""

from __future__ import annotations

import base64
import io
import json
from html.parser import HTMLParser

import numpy as np
import pytest

from hiball import cli, report


class _Page(HTMLParser):
    """Collects the figures (id → img src), the tables (id → rows of cell texts)."""

    def __init__(self) -> None:
        super().__init__()
        self.figures: dict[str, str] = {}
        self.tables: dict[str, list[list[str]]] = {}
        self._figure: str | None = None
        self._table: str | None = None
        self._cell: list[str] | None = None
        self.title = ""
        self._in_title = False

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "figure":
            self._figure = a.get("id")
        elif tag == "img" and self._figure is not None:
            self.figures[self._figure] = a.get("src", "")
        elif tag == "table":
            self._table = a.get("id")
            self.tables[self._table] = []
        elif tag == "tr" and self._table is not None:
            self.tables[self._table].append([])
        elif tag in ("td", "th") and self._table is not None:
            self._cell = []
        elif tag == "title":
            self._in_title = True

    def handle_endtag(self, tag):
        if tag == "figure":
            self._figure = None
        elif tag == "table":
            self._table = None
        elif tag in ("td", "th") and self._cell is not None and self._table is not None:
            self.tables[self._table][-1].append("".join(self._cell).strip())
            self._cell = None
        elif tag == "title":
            self._in_title = False

    def handle_data(self, data):
        if self._cell is not None:
            self._cell.append(data)
        if self._in_title:
            self.title += data


@pytest.fixture(scope="module")
def short_report(tmp_path_factory):
    out = tmp_path_factory.mktemp("report")
    data = report.build_report(out, duration_s=5.0, seed=2, grid_step_m=1.0, progress=False)
    return out, data


def test_report_has_every_figure_as_a_real_image(short_report):
    import matplotlib.image as mpimg

    out, data = short_report
    page = _Page()
    page.feed((out / "report.html").read_text(encoding="utf-8"))
    assert "hiball report" in page.title
    expected = [fig_id for fig_id, _ in report.FIGURES]
    assert sorted(page.figures) == sorted(expected)
    for fig_id, src in page.figures.items():
        assert src.startswith("data:image/png;base64,"), fig_id
        png = base64.b64decode(src.split(",", 1)[1], validate=True)
        assert png[:8] == b"\x89PNG\r\n\x1a\n", fig_id
        img = mpimg.imread(io.BytesIO(png), format="png")
        assert img.ndim == 3 and img.shape[0] > 100 and img.shape[1] > 100, fig_id
        # Not a blank page: a real plot has many distinct colours.
        assert len(np.unique(img.reshape(-1, img.shape[2]), axis=0)) > 20, fig_id


def test_report_table_sets_ours_beside_the_paper(short_report):
    out, data = short_report
    page = _Page()
    page.feed((out / "report.html").read_text(encoding="utf-8"))
    rows = page.tables["comparison"]
    assert rows[0] == ["quantity", "paper", "ours", "note"]
    quantities = {r[0]: r for r in rows[1:]}
    for q in ("estimate rate", "latency", "noise, still", "noise, moving", "absolute error, coupon", "innovations"):
        assert q in quantities, q
    assert "> 2,000" in quantities["estimate rate"][1]
    assert "0.5 mm" in quantities["absolute error, coupon"][1]
    assert "mm mean" in quantities["absolute error, coupon"][2]
    # The numbers behind the page are written too, and agree with it.
    saved = json.loads((out / "report.json").read_text(encoding="utf-8"))
    assert saved["coupon"]["mean_error_mm"] == pytest.approx(data["coupon"]["mean_error_mm"])
    assert saved["led_convergence"]["identical_to_run"] is True
    assert saved["innovations"]["walk"]["updates"] > 1000
    assert 0.0 < saved["innovations"]["walk"]["mean"] < 20


def test_report_cli_json(tmp_path, capsys):
    assert cli.main(["report", "--out", str(tmp_path / "r"), "--duration", "3", "--no-coupon", "--grid-step", "1.5", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert "coupon" not in out["figures"] and "innovations" in out["figures"]
    assert (tmp_path / "r" / "report.html").is_file()
    assert not [p for p in (tmp_path / "r").iterdir() if p.name.startswith(".tmp-")]  # written atomically
    # The two files are one set: the manifest holds both hashes, and the run finished.
    import hashlib

    manifest = json.loads((tmp_path / "r" / "manifest.json").read_text())
    assert manifest["complete"] is True and sorted(manifest["files"]) == ["report.html", "report.json"]
    for name, f in manifest["files"].items():
        assert hashlib.sha256((tmp_path / "r" / name).read_bytes()).hexdigest() == f["sha256"], name


def test_run_log_carries_the_innovations_of_updates_only():
    from hiball import lab

    the_lab, _ = lab.build_lab(path="walk", duration_s=1.0, seed=3)
    run = lab.simulate(the_lab, duration_s=1.0)
    d2 = np.asarray(run["innovation_mahalanobis2"])
    updated = np.asarray(run["kind"]) == 0
    assert d2.shape == updated.shape and updated.any()
    assert np.isfinite(d2[updated]).all() and (d2[updated] >= 0).all()
    assert np.isnan(d2[~updated]).all()
    # The notebook tracker reports the same per step.
    fresh, _ = lab.build_lab(path="walk", duration_s=1.0, seed=3)
    t = lab.Tracker(fresh)
    steps = [t.step() for _ in range(200)]
    assert all((s["kind"] == "updated") == np.isfinite(s["innovation_mahalanobis2"]) for s in steps)


def test_the_report_says_what_it_belongs_to(short_report):
    import html as html_mod
    import re

    from hiball import _hiball
    from hiball.ceiling import Ceiling

    out, data = short_report
    saved = json.loads((out / "report.json").read_text(encoding="utf-8"))
    digest = json.loads(_hiball.identity_for_ceiling(Ceiling.unc_default(), None))["layout_digest"]
    assert saved["identity"]["layout_digest"] == digest and saved["identity"]["sim_seed"] == saved["seed"]
    m = re.search(r'<meta name="hiball-identity" content="([^"]*)">', (out / "report.html").read_text(encoding="utf-8"))
    assert m and json.loads(html_mod.unescape(m.group(1))) == saved["identity"]
