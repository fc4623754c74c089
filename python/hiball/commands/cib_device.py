"""``hiball cib-device``: a simulated Ceiling-HiBall Interface Board (paper §4.3) as a process of
its own, serving the CIB protocol (``docs/cib-protocol.md``) on a TCP port.

    hiball cib-device --listen 127.0.0.1:4000 --path walk,slow --seed 1 --duration 60

Behind the port is a simulated lab (one HiBall per ``--path`` entry, up to four on the CIB's two
tethers); a host (:class:`hiball.cib.CibHost`) connects, flashes LEDs and reads LEPDs through
it. Only what a real board sends crosses the link — raw counts and the board's clock, never the
simulator's truth. The device serves one host at a time, accepts the next after a disconnect,
and stops when its clock reaches ``--duration`` (the paths' end), when ``--duration`` seconds of
wall time have passed since it started and no host is connected (alone, its clock never moves),
or on Ctrl-C, SIGTERM or SIGHUP — each prints the summary and exits with status 0.
"""

from __future__ import annotations

import argparse
from typing import Any
import json
import sys

from .. import lab as lab_mod
from .._hiball import cib_config_default_json
from ..cib import CibDevice
from ._checks import number
from .serve import Stopped, port_int, stop_on_terminate
from .simulate import positive_float, seed_int


def listen_address(text: str) -> tuple[str, int]:
    """argparse type: ``HOST:PORT`` (port 0 picks a free one)."""
    host, sep, port = text.rpartition(":")
    if not sep or not host:
        raise argparse.ArgumentTypeError(f"{text!r} is not HOST:PORT")
    return host, port_int(port)


fault_rate = number(float, "a number", lambda v: 0.0 <= v <= 0.2, "must be in [0, 0.2] (the fraction of frames hit by each of five faults)")
# The board's defaults and limits are the core's (one place).
_CIB = json.loads(cib_config_default_json())
window_int = number(int, "an integer", lambda v: 1 <= v <= int(_CIB["max_window"]), f"must be in 1..{_CIB['max_window']}")


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "cib-device",
        help="a simulated CIB serving the CIB protocol on a TCP port",
        description=(
            "A simulated Ceiling-HiBall Interface Board: a simulated lab behind the CIB protocol on a TCP port, for a host "
            "such as hiball serve --device tcp://HOST:PORT. Only raw counts and the board's clock cross the link."
        ),
        epilog="It stops when its clock reaches --duration (or the wall clock does, with no host connected), or on Ctrl-C, SIGTERM or SIGHUP; each prints the summary, exit status 0.",
    )
    p.add_argument("--listen", type=listen_address, default=("127.0.0.1", 0), metavar="HOST:PORT", help="address to listen on (default: 127.0.0.1:0, a free port, printed at start-up)")
    p.add_argument("--path", default="walk", metavar="NAME[,NAME...]|FILE.tum", help="each HiBall's motion, comma-separated, up to four (default: walk)")
    p.add_argument("--duration", type=positive_float, default=60.0, metavar="SECONDS", help="length of the paths; the device stops when its clock gets there, or after that much wall time when no host is connected (default: 60)")
    p.add_argument("--seed", type=seed_int, default=1, metavar="N", help="seed of the lab (default: 1); a host's twin lab must use the same")
    p.add_argument("--window", type=window_int, default=None, metavar="N", help=f"requests accepted outstanding, 1..{_CIB['max_window']} (default: {_CIB['device']['window']})")
    p.add_argument("--fault-rate", type=fault_rate, default=0.0, metavar="P", help="inject each fault (corrupt, truncate, duplicate, reorder, drop) into this fraction of frames (default: 0)")
    p.add_argument("--site", default=None, metavar="DIR", help="simulate the lab of the site in DIR (hiball site init): its ceiling, seed, HiBalls and their paths (instead of --path and --seed)")
    p.add_argument("--json", action="store_true", help="print the final counters as one JSON object")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    paths: Any = [s for s in args.path.split(",") if s] if "," in args.path else args.path
    lab_kw: dict[str, Any] = {}
    if args.site is not None:
        # The site's simulated lab: its ceiling, seed, balls and their paths.
        from .. import site as site_mod
        from .._hiball import Ceiling

        s = site_mod.load(args.site)
        if s["simulation"] is None:
            print(f"hiball cib-device: error: --site {args.site}: the site is for real hardware; there is no lab to simulate", file=sys.stderr)
            return 2
        args.seed = int(s["simulation"]["seed"])
        paths = [b["path"] or "walk" for b in s["balls"]]
        if s["layout_file"]:
            lab_kw["ceiling"] = Ceiling.from_file(s["layout_file"])
        if s["simulation"].get("led_error_sigma_m") is not None:
            lab_kw["led_error_sigma_m"] = s["simulation"]["led_error_sigma_m"]
    the_lab, _ = lab_mod.build_lab(path=paths, duration_s=args.duration, seed=args.seed, **lab_kw)
    host, port = args.listen
    duration = min(float(args.duration), float(the_lab.duration_s))
    device = CibDevice(the_lab, host, port, window=args.window, fault_rate=args.fault_rate, fault_seed=args.seed, until_s=duration)
    print(
        f"hiball cib-device: listening on {host}:{device.port} ({the_lab.num_balls} HiBall(s); "
        f"serving until the device clock reaches {duration:g} s, or as long of wall time with no host, or Ctrl-C)",
        file=sys.stderr,
        flush=True,
    )
    try:
        with stop_on_terminate():
            stats = device.serve(wall_s=duration)
    except (KeyboardInterrupt, Stopped):
        stats = device.stats()
    if args.json:
        print(json.dumps(stats))
    else:
        rx = stats["rx"]
        print(
            f"served {stats['connections']} connection(s): {stats['measurements']} measurements "
            f"(per port {stats['per_port']}), device clock {device.now_s:.3f} s; received "
            f"{rx['rx_crc_errors']} corrupt, {rx['rx_malformed']} malformed, {rx['rx_out_of_order']} out-of-order, "
            f"{rx['rx_duplicates']} duplicate frame(s); {stats['resent']} answers resent, {stats['naks_sent']} NAKs"
        )
    return 0
