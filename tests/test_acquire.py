"""Acquisition from Python (paper §5.5): ``hiball.lab.acquire`` finds a ball from nothing."""

import numpy as np
import pytest

from hiball import lab


def test_acquire_finds_a_still_ball_from_nothing():
    the_lab, _ = lab.build_lab("stationary", duration_s=5.0, seed=3)
    r = lab.acquire(the_lab)
    assert r["locked"], r
    assert 0.0 < r["duration_s"] < 1.0
    assert r["measurements"] >= r["patch_measurements"] + r["verify_measurements"]
    assert r["hits"] >= 1 and r["hypotheses_verified"] >= 1
    # the design LED map (LEDs off by 3 mm) limits the accuracy to a few millimetres
    assert r["position_error_m"] < 5e-3
    assert r["position_std_m"] < 4e-3
    assert np.isclose(np.linalg.norm(r["quat_xyzw"]), 1.0)
    # the lab's clock moved on by the acquisition's duration
    assert the_lab.now_s == pytest.approx(r["ended_s"])


def test_acquire_gives_up_when_nothing_can_be_seen():
    the_lab, _ = lab.build_lab("stationary", duration_s=5.0, seed=3)
    # a scan of at most 50 cycles, far too few to find anything
    r = lab.acquire(the_lab, acquire={"max_measurements": 50})
    assert not r["locked"]
    assert "position_m" not in r
    assert r["measurements"] >= 50


def test_acquire_refuses_bad_input():
    the_lab, _ = lab.build_lab("stationary", duration_s=2.0, seed=3)
    with pytest.raises(ValueError, match="ball"):
        lab.acquire(the_lab, ball=3)
    with pytest.raises(ValueError, match="scan_stride"):
        lab.acquire(the_lab, acquire={"scan_stride": 0})
    with pytest.raises(ValueError, match="unknown"):
        lab.acquire(the_lab, acquire={"no_such_key": 1})


@pytest.mark.parametrize("path,seed", [("stationary", 3), ("walk", 4), ("vigorous", 5)])
def test_every_hypothesis_verification_turned_down_has_the_lock_monitors_reason(path, seed):
    the_lab, _ = lab.build_lab(path, duration_s=5.0, seed=seed)
    r = lab.acquire(the_lab)
    rejected = r["rejected"]
    assert set(rejected) == {"no_led_in_view", "misses", "innovations", "uncertain", "unconverged"}
    # Each hypothesis verified either was handed over (the one that locked) or was turned down
    # for exactly one reason.
    assert sum(rejected.values()) == r["hypotheses_verified"] - (1 if r["locked"] else 0), r


@pytest.mark.parametrize(
    "rule,reason",
    [
        ({"accept_position_std_m": 1e-5}, "uncertain"),
        ({"max_verify_measurements": 30}, "unconverged"),
        ({"accept_max_mean_nis": 0.01}, "innovations"),
    ],
)
def test_a_verification_that_cannot_pass_says_which_rule_failed(rule, reason):
    the_lab, _ = lab.build_lab("walk", duration_s=5.0, seed=4)
    r = lab.acquire(the_lab, acquire={**rule, "max_measurements": 3000})
    assert not r["locked"]
    assert r["rejected"][reason] >= 1, r["rejected"]
    others = {"uncertain", "unconverged", "innovations"} - {reason}
    assert all(r["rejected"][k] == 0 for k in others), r["rejected"]
    assert sum(r["rejected"].values()) == r["hypotheses_verified"]
