"""Tests of hiball.ceiling through the Python API."""

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import hiball
from hiball.ceiling import Ceiling, PulseGuard, radiant_intensity_w_per_sr

DATA = Path(__file__).resolve().parent.parent / "crates" / "hiball-models" / "data"


@pytest.fixture(scope="module")
def unc():
    return Ceiling.unc_default()


def test_default_lab_figures(unc):
    assert len(unc) == 3008  # "approximately 3,000 LEDs" (§4.2)
    assert unc.panels == 94
    assert unc.height_m == 2.95
    pos = unc.positions()
    assert pos.shape == (3008, 3) and pos.dtype == np.float64
    assert np.all(pos[:, 2] == 2.95)
    assert np.allclose(unc.normals(), [0.0, 0.0, -1.0])
    # About 5.5 m x 8.5 m: the cells span 9 x 0.61 by 14 x 0.61 m.
    (x0, y0), (x1, y1) = unc.bounds_xy()
    assert 5.3 < x1 - x0 < 5.6 and 8.3 < y1 - y0 < 8.6


def test_default_lab_is_l_shaped(unc):
    pos = unc.positions()
    # The storage room (x > 3.05 m, y > 3.66 m) is empty; the L covers 94 cells of 0.61 m.
    in_room = (pos[:, 0] > 3.05) & (pos[:, 1] > 3.66)
    assert not in_room.any()
    assert unc.leds_in_box((3.06, 3.67), (10, 10)).size == 0
    area = unc.panels * 0.61**2
    assert abs(area - 35.0) < 0.05
    bbox_area = 9 * 14 * 0.61**2
    assert area < 0.8 * bbox_area


def test_example_layouts_load():
    counts = {"rectangle.toml": 1536, "checkerboard.toml": 1024, "strips.toml": 720, "unc_lab.toml": 3008}
    for name, n in counts.items():
        assert len(Ceiling.from_file(DATA / name)) == n
    assert len(Ceiling.from_file(str(DATA / "example_layout.toml"))) == 16 * 32 + 70


def test_malformed_layout_file_names_file_and_line(tmp_path):
    bad = tmp_path / "broken_lab.toml"
    bad.write_text("height_m = 3.0\n\n[[panel_grid]]\norigin_m = [0, 0]\ncolumns = 4\nrows = 2\nport = 7\n")
    with pytest.raises(hiball.ParseError) as exc:
        Ceiling.from_file(bad)
    msg = str(exc.value)
    assert str(bad) in msg and ":7:" in msg and "port" in msg
    assert isinstance(exc.value, ValueError)


@pytest.mark.parametrize(
    "src, line, what",
    [
        ("height_m = 3\n[[panel]]\ncentre_m = [0, 0]\nsize = 2\n", 4, "unknown field `size`"),
        ("height_m = 3\n[[panel_grid]]\norigin_m = [0, 0]\ncolumns = -2\nrows = 1\n", 4, "columns"),
        ("height_m = 3\n[[panel]]\ncentre_m = [nan, 0]\n", 3, "finite"),
        ("height_m = 3\n[[panel]]\ncentre_m = [1, 1]\n[[panel]]\ncentre_m = [1, 1]\n", 4, "overlapping LEDs"),
        ("height_m = 3\n[[panel]\n", 2, ""),
    ],
)
def test_malformed_layout_strings(src, line, what):
    with pytest.raises(ValueError) as exc:
        Ceiling.from_toml(src, "lab.toml")
    assert str(exc.value).startswith(f"lab.toml:{line}:"), str(exc.value)
    assert what in str(exc.value)


def test_missing_file_is_oserror(tmp_path):
    with pytest.raises(OSError):
        Ceiling.from_file(tmp_path / "nope.toml")


def test_addresses_round_trip(unc):
    addr = unc.addresses()
    assert addr.shape == (3008, 3)
    assert set(np.unique(addr[:, 0])) == {0, 1, 2, 3}
    assert addr[:, 2].min() == 0 and addr[:, 2].max() == 31
    for i in range(len(unc)):
        port, code, led = (int(v) for v in addr[i])
        assert unc.led_at(port, code, led) == i
        assert unc.address_of(i) == (port, code, led)
    # Each port's chain codes are 0..len-1.
    for port in range(4):
        codes = np.unique(addr[addr[:, 0] == port, 1])
        assert np.array_equal(codes, np.arange(unc.chain_length(port)))


def test_address_errors(unc):
    n = unc.chain_length(2)
    with pytest.raises(hiball.InvalidInputError, match="past the end"):
        unc.led_at(2, n, 0)
    with pytest.raises(hiball.InvalidInputError):
        unc.led_at(4, 0, 0)
    with pytest.raises(hiball.InvalidInputError):
        unc.led_at(-1, 0, 0)
    with pytest.raises(hiball.InvalidInputError):
        unc.address_of(3008)


@settings(max_examples=200, deadline=None)
@given(
    cx=st.floats(-1, 7), cy=st.floats(-1, 10), w=st.floats(0, 2), h=st.floats(0, 2),
)
def test_leds_in_box_matches_brute_force(unc, cx, cy, w, h):
    pos = unc.positions()
    lo, hi = (cx - w / 2, cy - h / 2), (cx + w / 2, cy + h / 2)
    got = np.sort(unc.leds_in_box(lo, hi))
    inside = (pos[:, 0] >= lo[0]) & (pos[:, 0] <= hi[0]) & (pos[:, 1] >= lo[1]) & (pos[:, 1] <= hi[1])
    assert np.array_equal(got, np.flatnonzero(inside))


def test_pulse_guard(unc):
    g = PulseGuard(unc)
    assert g.limits["max_current_a"] == 2.0 and g.limits["off_to_on_ratio"] == 50.0
    g.record(0, 2.0, 200e-6, 0.0)
    with pytest.raises(hiball.LimitError, match="duty cycle"):
        g.check(0, 1.0, 100e-6, 5e-3)
    t = g.earliest_start_s(0, 100e-6)
    assert math.isclose(t, 200e-6 + 50 * 200e-6)
    g.check(0, 1.0, 100e-6, t)
    with pytest.raises(hiball.LimitError):
        g.check(1, 2.5, 100e-6, 1.0)
    with pytest.raises(hiball.LimitError):
        g.check(1, 1.0, 300e-6, 1.0)
    with pytest.raises(hiball.InvalidInputError):
        g.check(1, float("nan"), 100e-6, 1.0)
    with pytest.raises(hiball.InvalidInputError):
        g.check(-1, 1.0, 100e-6, 1.0)
    # One LED at a time on a port (LED 1 is on LED 0's panel); another port is free.
    same = 1
    other = int(np.flatnonzero(unc.addresses()[:, 0] != unc.address_of(0)[0])[0])
    with pytest.raises(hiball.LimitError, match="busy"):
        g.check(same, 1.0, 10e-6, 100e-6)
    g.check(other, 1.0, 10e-6, 100e-6)
    with pytest.raises(hiball.InvalidInputError):
        PulseGuard(unc, max_current_a=-1.0)


def test_emitter_model():
    i0 = radiant_intensity_w_per_sr(1.0, 0.0)
    assert i0 > 0
    assert math.isclose(radiant_intensity_w_per_sr(1.0, math.radians(65)), i0 / 2)
    assert math.isclose(radiant_intensity_w_per_sr(2.0, 0.2), 2 * radiant_intensity_w_per_sr(1.0, 0.2))
    assert radiant_intensity_w_per_sr(1.0, math.radians(95)) == 0.0


def test_rectangle_and_repr():
    c = Ceiling.rectangle(3, 2, 2.7)
    assert len(c) == 192 and c.panels == 6 and c.height_m == 2.7
    assert "leds=192" in repr(c)
    assert np.array_equal(c.panel_of()[:33], [0] * 32 + [1])
    with pytest.raises(hiball.InvalidInputError):
        Ceiling.rectangle(0, 2, 2.7)
