"""The information (Cramér–Rao) bound's binding: arrays of the grid's shape, the 1/√T law, more
readings never worse, and bad input refused with the input named."""

from __future__ import annotations

import numpy as np
import pytest

from hiball import InvalidInputError, _hiball


def test_bound_map_shapes_and_the_square_root_law() -> None:
    xs = np.array([1.5, 2.79])
    ys = np.array([1.0, 1.88, 2.8])
    one = _hiball.information_bound_map(xs, ys, 1.7, 0.0)
    four = _hiball.information_bound_map(xs, ys, 1.7, 0.0, duration_s=4.0)
    assert one["sigma_position_mm"].shape == (3, 2)
    assert one["information"].shape == (3, 2, 6, 6)
    assert one["duration_s"] == 1.0
    # Under the ceiling's middle: sub-0.1 mm and sub-0.01° for a second of readings.
    assert np.all(one["sigma_position_mm"] < 0.1) and np.all(one["sigma_orientation_deg"] < 0.01)
    assert np.all(one["readings_per_s"] > 1000) and np.all(one["views"] >= 6)
    np.testing.assert_allclose(four["sigma_position_mm"], one["sigma_position_mm"] / 2, rtol=1e-9)
    np.testing.assert_allclose(four["information"], 4 * one["information"], rtol=1e-9)
    # The information is symmetric positive definite.
    j = one["information"][0, 0]
    np.testing.assert_allclose(j, j.T, rtol=1e-12, atol=0)
    assert np.all(np.linalg.eigvalsh(j) > 0)


def test_crouching_is_worse_than_standing() -> None:
    xs = np.array([2.79])
    ys = np.array([1.88])
    stand = _hiball.information_bound_map(xs, ys, 1.7, 0.0)
    crouch = _hiball.information_bound_map(xs, ys, 1.0, 0.0)
    assert crouch["sigma_position_mm"][0, 0] > stand["sigma_position_mm"][0, 0]


@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"xs_m": np.array([]), "ys_m": np.array([1.0])}, "xs_m"),
        ({"xs_m": np.array([1.0]), "ys_m": np.array([np.nan])}, "ys_m"),
        ({"xs_m": np.array([1.0]), "ys_m": np.array([1.0]), "duration_s": -1.0}, "duration_s"),
    ],
)
def test_bad_input_is_refused(kwargs: dict[str, object], name: str) -> None:
    args = {"height_m": 1.7, "yaw_rad": 0.0, **kwargs}
    with pytest.raises(InvalidInputError, match=name):
        _hiball.information_bound_map(**args)  # type: ignore[arg-type]
