"""Every default lives in the Rust core: the binding's signatures and the command line take
theirs from it, never a number of their own."""

from __future__ import annotations

import json
import pathlib
import re

from hiball import _hiball
from hiball.commands import cib_device, serve

BINDING = pathlib.Path(__file__).resolve().parents[1] / "crates" / "hiball-py" / "src"

#: Numeric keyword defaults a binding signature may carry because they are not a setting of the
#: system: an index, a sentinel, or "off".
NOT_SETTINGS = {
    "ball=0": "the first HiBall (an index)",
    "port=0": "pick a free port (a sentinel the OS resolves)",
    "fault_rate=0.0": "no injected faults",
    "seed=0": "the bench measurement's own RNG stream, not the lab's seed",
    "seed=1": "the scenario catalogue's seed 1",
}


def test_binding_signatures_leave_numeric_defaults_to_the_core() -> None:
    found = []
    for rs in sorted(BINDING.glob("*.rs")):
        for sig in re.findall(r"signature\s*=\s*\((.*?)\)\)\]", rs.read_text(), flags=re.S):
            for m in re.finditer(r"\b([a-z_]+)\s*=\s*(-?[0-9][0-9._e-]*)", sig):
                key = f"{m.group(1)}={m.group(2)}"
                if key not in NOT_SETTINGS:
                    found.append(f"{rs.name}: {key}")
    assert not found, "numeric defaults in the binding that belong in the core's options: " + ", ".join(found)


def test_serve_and_cib_device_take_their_defaults_from_the_core() -> None:
    import argparse

    core = json.loads(_hiball.server_options_default_json())
    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers()
    serve.add_parser(sub)
    cib_device.add_parser(sub)
    a = parser.parse_args(["serve"])
    assert (a.host, a.vrpn_port, a.http_port, a.vrpn_device, a.display_rate) == (core["host"], core["vrpn_port"], core["http_port"], core["vrpn_device"], core["display_rate_hz"])
    # cib-device leaves the window to the core (None: the device's default).
    assert parser.parse_args(["cib-device"]).window is None
    assert (core["vrpn_port"], core["http_port"], core["vrpn_device"]) == (3883, 8080, "Tracker0"), "VRPN's registered port and the stock device name"
    cib = json.loads(_hiball.cib_config_default_json())
    assert 1 <= cib["device"]["window"] <= cib["max_window"]
    assert cib_device.window_int(str(cib["max_window"])) == cib["max_window"]


def test_pulse_guard_without_limits_has_the_cores_limits() -> None:
    from hiball.ceiling import Ceiling, PulseGuard

    g = PulseGuard(Ceiling.unc_default())
    assert g.limits["max_current_a"] == 2.0 and g.limits["max_on_time_s"] == 200e-6, "§4.2's 2 A and 200 µs"
    assert PulseGuard(Ceiling.unc_default(), max_current_a=1.0).limits["max_on_time_s"] == g.limits["max_on_time_s"]
