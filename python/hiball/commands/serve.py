"""``hiball serve``: track in real time and publish every estimate over VRPN (paper §6.1: the
HiBall's applications read it through VRPN).

The simulated lab stands in for the hardware; the tracking loop runs paced by its measurement
clock, and each locked estimate goes out as a ``vrpn_Tracker`` Pos_Quat and velocity report of
device ``Tracker0`` (one sensor per HiBall), so stock VRPN clients (``vrpn_print_devices
Tracker0@localhost``, vrpn_client_ros, game-engine plugins) can read it. Binds to localhost
unless told otherwise. ``--record FILE.mcap`` records the session for ``hiball replay``. (The CIB
protocol, the WebSocket feed and the live viewer are the rest of issue 6.)
"""

from __future__ import annotations

import argparse
import json
import sys

from .. import lab as lab_mod
from .._hiball import VrpnServer, serve_simulation
from .simulate import positive_float, seed_int


def port_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a port number") from None
    if not 0 <= v <= 65535:
        raise argparse.ArgumentTypeError(f"{v} is not a port number (0..65535; 0 picks a free one)")
    return v


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("serve", help="track in real time and publish the estimates over VRPN")
    p.add_argument("--path", default="walk", metavar="NAME|FILE.tum", help="the simulated user's motion (default: walk)")
    p.add_argument("--duration", type=positive_float, default=60.0, metavar="SECONDS", help="how long to serve, seconds (default: 60; at most the path's length)")
    p.add_argument("--seed", type=seed_int, default=1, metavar="N", help="seed of the lab and the tracker (default: 1)")
    p.add_argument("--host", default="127.0.0.1", help="IPv4 address to bind (default: 127.0.0.1, this machine only)")
    p.add_argument("--vrpn-port", type=port_int, default=3883, metavar="PORT", help="VRPN TCP and UDP port (default: 3883; 0 picks a free one, printed at start-up)")
    p.add_argument("--device", default="Tracker0", help="VRPN device name (default: Tracker0)")
    p.add_argument("--record", default=None, metavar="FILE.mcap", help="record every measurement and estimate, LED snapshots and the run metadata (MCAP); hiball replay FILE re-runs the filter on it")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    the_lab, _ = lab_mod.build_lab(path=args.path, duration_s=args.duration, seed=args.seed)
    server = VrpnServer(args.host, args.vrpn_port, args.device)
    duration = min(float(args.duration), float(the_lab.duration_s))
    port = server.port
    print(f"hiball serve: VRPN {args.device}@{args.host}:{port} for {duration:g} s (Ctrl-C stops after the run)", file=sys.stderr, flush=True)
    try:
        summary = serve_simulation(
            the_lab,
            server,
            json.dumps(lab_mod.tracker_config(seed=int(args.seed))),
            json.dumps(lab_mod.run_options(duration_s=duration, seed=int(args.seed))),
            record=args.record,
        )
        summary["server"] = server.stats()
    finally:
        server.shutdown()
    summary["vrpn_port"] = port
    if args.json:
        print(json.dumps(summary))
    else:
        s = summary["server"]
        print(
            f"served {summary['sim_duration_s']:.2f} s: {summary['published']} estimates published "
            f"({summary['unlocked']} withheld while not in lock), lag at most {1e3 * summary['max_lag_s']:.1f} ms; "
            f"{s['clients_total']} client(s), {s['reports_dropped']} reports dropped for slow clients"
        )
        if "record" in summary:
            r = summary["record"]
            print(f"recorded {r['measurements']} measurements, {r['estimates']} estimates, {r['led_snapshots']} LED snapshots to {args.record} ({r['bytes'] / 1e6:.1f} MB)")
    return 0
