"""``hiball serve``: track in real time and publish every estimate over VRPN and to a live view in
the browser (paper §6.1: the HiBall's applications read it through VRPN).

The device is the simulated lab (``--device sim``, the default), an interface board speaking the
CIB protocol over TCP (``--device tcp://HOST:PORT``, e.g. ``hiball cib-device``), or a recording
served again in its recorded timing (``--device replay:FILE.mcap``). Over TCP the tracker knows
the built-in lab's ceiling and the camera model of ``--camera-file`` (else the design pinhole)
and starts from nothing (acquisition); a replay's tracker comes from the recording. Only the
simulator knows the truth, so only it gets error plots. The tracking loop runs paced by the
device's measurement clock, and each locked estimate goes out as a ``vrpn_Tracker`` Pos_Quat and velocity report of
device ``Tracker0`` (``--vrpn-device``; one sensor per HiBall), so stock VRPN clients (``vrpn_print_devices
Tracker0@localhost``, vrpn_client_ros, game-engine plugins) can read it. The live viewer is at
``http://HOST:HTTP_PORT/``: the room, the ceiling's LEDs coloured by autocalibration confidence,
each HiBall's pose and trail, the LED flashing now, noise and error plots; its JSON feed is the
WebSocket at ``/ws``. Binds to localhost unless told otherwise. ``--record FILE.mcap`` records
the session for ``hiball replay``.

One to four HiBalls (the CIB's limit, §4.3): ``--path head=walk,hand=vigorous`` names each ball
and its motion (a built-in path or a TUM file); ``--balls N`` repeats one path for N balls (each
with its own seed). VRPN sensor numbers follow the order given. Over TCP the board says how many
HiBalls it has.

``--predict-ms N`` (> 0, at most 100) also publishes each ball's pose predicted N ms ahead (the
tracker's ``pose_at``: the filter's own prediction, as a display asks for the moment its photons
leave the screen) after each of its locked estimates, as a second sensor: sensor ``b`` is ball
``b``'s current pose, sensor ``b + 4`` the same ball predicted (``4`` whatever the number of
balls; a report's time is the time its pose is for, so the predicted one leads by N ms).

Ctrl-C, SIGTERM and SIGHUP stop it cleanly: the summary is printed, any recording is closed,
and the exit status is 0.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import re
import signal
import sys
from collections.abc import Iterator
from typing import Any

from .. import lab as lab_mod
from .._hiball import FoxgloveServer, VrpnServer, WebServer, pose_at_limits, predicted_sensor_offset, run_device, serve_simulation, server_options_default_json
from ._checks import input_file, load_layout, new_output_file, number, output_file, refuse_with_site
from .simulate import positive_float, seed_int

MAX_BALLS = 4
#: The server's defaults, from the core (a site's ``[server]`` section starts from the same).
SERVER_DEFAULTS = json.loads(server_options_default_json())
_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_-]{0,31}$")


port_int = number(int, "a port number", lambda v: 0 <= v <= 65535, "must be in 0..65535 (0 picks a free one)")


def device_spec(text: str) -> str:
    """argparse type: ``sim``, ``tcp://HOST:PORT`` or ``replay:FILE.mcap`` (the file must exist)."""
    if text == "sim":
        return text
    if text.startswith("tcp://"):
        host, sep, port = text[len("tcp://"):].rpartition(":")
        if not sep or not host:
            raise argparse.ArgumentTypeError(f"{text!r}: write tcp://HOST:PORT")
        try:
            p = int(port)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r}: {port!r} is not a port number") from None
        if not 1 <= p <= 65535:
            raise argparse.ArgumentTypeError(f"{text!r}: port {p} is not in 1..65535")
        return text
    if text.startswith("replay:"):
        path = text[len("replay:"):]
        if not path:
            raise argparse.ArgumentTypeError(f"{text!r}: write replay:FILE.mcap")
        if not os.path.isfile(path):
            raise argparse.ArgumentTypeError(f"{text!r}: no such recording {path!r}")
        return text
    raise argparse.ArgumentTypeError(f"{text!r} is not sim, tcp://HOST:PORT or replay:FILE.mcap")


NO_CAMERA_ERROR = (
    "--device {device}: a board's HiBalls need their bench calibrations (§5.1): give --site DIR (hiball site init) "
    "or --camera-file FILE (hiball calibrate --out FILE)"
)


class Stopped(Exception):
    """Raised by the SIGTERM/SIGHUP handler: the running loop stops cleanly after its step."""


@contextlib.contextmanager
def stop_on_terminate() -> Iterator[None]:
    """While inside, SIGTERM and SIGHUP raise :class:`Stopped` (the tracking loop, which checks
    for signals, then stops cleanly after the current step); the old handlers come back after."""

    def handler(signum: int, frame: Any) -> None:
        raise Stopped(signal.Signals(signum).name)

    old = {s: signal.signal(s, handler) for s in (signal.SIGTERM, signal.SIGHUP)}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def balls_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number of HiBalls") from None
    if not 1 <= v <= MAX_BALLS:
        raise argparse.ArgumentTypeError(f"{v} HiBalls: a CIB serves 1 to {MAX_BALLS} (§4.3)")
    return v


def parse_balls(path_arg: str, balls: int | None) -> list[tuple[str, str]]:
    """The ``--path`` / ``--balls`` pair as ``[(name, path), ...]``, one per HiBall.

    ``path_arg`` is a comma-separated list of ``[NAME=]PATH`` (PATH a built-in path name or a TUM
    file; an item that is an existing file is taken whole). Unnamed balls are ``ball0``,
    ``ball1``, ... by position. ``balls`` repeats a single path that many times (a given name gets
    the ball's number appended: ``head0``, ``head1``); with a list it must match its length. Raises ``ValueError`` naming the item that is wrong."""
    items = [p.strip() for p in path_arg.split(",")] if not os.path.exists(path_arg) else [path_arg]
    if any(not p for p in items):
        raise ValueError(f"--path {path_arg!r}: an empty item (write NAME=PATH,NAME=PATH)")
    pairs: list[tuple[str | None, str]] = []
    for item in items:
        name, sep, rest = item.partition("=")
        if sep and not os.path.exists(item):
            if not _NAME.match(name):
                raise ValueError(f"--path item {item!r}: ball name {name!r} must be a letter then letters, digits, '_' or '-'")
            if not rest:
                raise ValueError(f"--path item {item!r}: no path after '='")
            pairs.append((name, rest))
        else:
            pairs.append((None, item))
    if balls is not None:
        if len(pairs) == 1 and balls > 1:
            # One path for every ball: a given name gets the ball's number appended.
            first, path = pairs[0]
            pairs = [(None if first is None else f"{first}{i}", path) for i in range(balls)]
        elif len(pairs) > 1 and len(pairs) != balls:
            raise ValueError(f"--balls {balls} but --path lists {len(pairs)} paths")
    if not 1 <= len(pairs) <= MAX_BALLS:
        raise ValueError(f"--path lists {len(pairs)} HiBalls: a CIB serves 1 to {MAX_BALLS} (§4.3)")
    out = [(name if name is not None else f"ball{i}", path) for i, (name, path) in enumerate(pairs)]
    names = [n for n, _ in out]
    dupes = sorted({n for n in names if names.count(n) > 1})
    if dupes:
        raise ValueError(f"--path: ball name(s) {', '.join(dupes)} used twice")
    return out


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "serve",
        help="track in real time; publish over VRPN and to a live view in the browser",
        description=(
            "Track in real time on a device (the simulated lab, an interface board over TCP, or a recording served "
            "again) and publish every locked estimate over VRPN and to a live 3-D view in the browser."
        ),
        epilog="Ctrl-C, SIGTERM and SIGHUP stop it cleanly: the summary is printed, a recording is closed, exit status 0.",
    )
    p.add_argument(
        "--device",
        type=device_spec,
        default="sim",
        metavar="SPEC",
        help="where measurements come from: sim (the simulated lab, default), tcp://HOST:PORT (an interface board, e.g. hiball cib-device) or replay:FILE.mcap (a recording, in its recorded timing)",
    )
    p.add_argument("--camera-file", default=None, metavar="FILE", help="with --device tcp://: every HiBall's camera model from this calibration file (hiball calibrate --out FILE; default: the design pinhole)")
    p.add_argument(
        "--path",
        default=None,
        metavar="[NAME=]PATH,...",
        help="each HiBall's motion, a built-in path or a TUM file, optionally named: e.g. walk, or head=walk,hand=vigorous (default: walk)",
    )
    from .simulate import CAMERAS, add_up_axis_argument

    add_up_axis_argument(p)
    p.add_argument("--camera", choices=CAMERAS, default=None, help="the trackers' camera model (default: bench, each unit's bench calibration on the simulated goniometer)")
    p.add_argument("--balls", type=balls_int, default=None, metavar="N", help="serve N HiBalls (1-4) on the one --path, each with its own seed")
    p.add_argument("--duration", type=positive_float, default=60.0, metavar="SECONDS", help="how long to serve, seconds (default: 60; at most the path's length)")
    p.add_argument("--seed", type=seed_int, default=1, metavar="N", help="seed of the lab and the tracker (default: 1)")
    d = SERVER_DEFAULTS
    p.add_argument("--host", default=d["host"], help=f"IPv4 address to bind (default: {d['host']})")
    p.add_argument("--vrpn-port", type=port_int, default=d["vrpn_port"], metavar="PORT", help=f"VRPN TCP and UDP port (default: {d['vrpn_port']}; 0 picks a free one, printed at start-up)")
    p.add_argument("--http-port", type=port_int, default=d["http_port"], metavar="PORT", help=f"the live viewer's HTTP/WebSocket port (default: {d['http_port']}; 0 picks a free one, printed at start-up)")
    p.add_argument("--no-viewer", dest="viewer", action="store_false", help="serve VRPN only, no HTTP port")
    p.add_argument("--allow-origin", action="append", default=[], metavar="ORIGIN", help="let pages from ORIGIN (http://host:port) read the viewer's feed, besides the viewer's own page (repeatable; other sites' pages are refused with 403)")
    p.add_argument("--foxglove-port", type=port_int, default=None, metavar="PORT", help="also publish live to the Foxglove app (Foxglove WebSocket protocol) on this port: each ball's pose (/tf, /hiball/ballN/pose), its σ and lock (/hiball/ballN/status), the LEDs coloured by confidence (/hiball/led_scene); off unless given; 0 picks a free one, printed at start-up")
    p.add_argument("--display-rate", type=positive_float, default=d["display_rate_hz"], metavar="HZ", help=f"viewer pose messages per ball per second (default: {d['display_rate_hz']:g})")
    p.add_argument("--start-from-truth", action="store_true", help="with the simulated lab: start each tracker from the simulator's true pose (plus a small error) instead of acquiring it from nothing (§5.5), the privileged start for studies (a recording of it can be replayed with another tuning)")
    p.add_argument(
        "--predict-ms", type=predict_ms_value, default=None, metavar="MS",
        help=f"also publish each ball's pose predicted MS ahead (> 0, at most {pose_at_limits()[0] * 1e3:g}; the tracker's own prediction) as a second VRPN sensor: "
        f"sensor B is ball B's current pose, sensor B+{predicted_sensor_offset()} the same ball MS ms ahead (report time = the time the pose is for)",
    )
    p.add_argument("--vrpn-device", default=d["vrpn_device"], metavar="NAME", help=f"VRPN device name (default: {d['vrpn_device']})")
    p.add_argument("--layout", type=input_file, default=None, metavar="FILE.toml", help="ceiling layout file (default: the built-in UNC lab)")
    p.add_argument("--record", type=new_output_file, default=None, metavar="FILE.mcap", help="record every measurement and estimate, LED snapshots and the run metadata, with Foxglove channels for viewing (MCAP, zstd) into a new file (never over an existing one); hiball replay FILE re-runs the filter on it")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    p.add_argument("--site", default=None, metavar="DIR", help="serve the site in DIR (hiball site init): its ceiling, balls and their names and paths, seed, tracker options, host, ports and device name; its LED database is loaded at start and saved while serving (at the site's interval, and at exit) from balls in lock; --path, --balls and --layout are refused with it")
    p.set_defaults(func=run)


def apply_site(args: argparse.Namespace, simulated: bool = True) -> tuple[dict[str, Any], object]:
    """Translate ``--site DIR`` into the options ``serve`` takes; returns the site's summary and
    its ceiling."""
    from .. import site as site_mod
    from .._hiball import Ceiling

    s = site_mod.load(args.site)
    for w in s["warnings"]:
        print(f"hiball serve: warning: {w}", file=sys.stderr)
    if simulated and s["simulation"] is None:
        raise ValueError(f"--site {args.site}: the site is for real hardware; serve it with --device tcp://HOST:PORT")
    srv = s["server"]
    args.host, args.vrpn_port, args.http_port, args.vrpn_device = srv["host"], srv["vrpn_port"], srv["http_port"], srv["vrpn_device"]
    args.viewer = bool(args.viewer and srv["viewer"])
    args.display_rate = srv["display_rate_hz"]
    if s["simulation"] is not None:
        args.seed = int(s["simulation"]["seed"])
    args.path = ",".join(f"{b['name']}={b['path'] or 'walk'}" for b in s["balls"])
    args.balls = None
    ceiling = Ceiling.from_file(s["layout_file"]) if s["layout_file"] else Ceiling.unc_default()
    return s, ceiling


def run(args: argparse.Namespace) -> int:
    args.site_info = args.site_ceiling = None
    # The site's file names its balls, their paths and its ceiling: a given option would be dropped.
    refuse_with_site(args, ("--path", "--balls", "--layout"))
    args.layout_ceiling = load_layout(args.layout) if args.device == "sim" else None  # before any port is bound
    if getattr(args, "site", None) is not None:
        if args.device.startswith("replay:"):
            print("hiball serve: error: --site: a replay uses the recorded site; give --device sim or tcp://HOST:PORT", file=sys.stderr)
            return 2
        args.site_info, args.site_ceiling = apply_site(args, simulated=args.device == "sim")
    if args.path is None:
        args.path = "walk"
    if args.start_from_truth and args.device != "sim":
        print("hiball serve: error: --start-from-truth: only the simulated lab (--device sim) knows the true pose", file=sys.stderr)
        return 2
    if args.device.startswith("tcp://") and args.camera_file is None and args.site_info is None:
        print(f"hiball serve: error: {NO_CAMERA_ERROR.format(device=args.device)}", file=sys.stderr)
        return 2
    try:
        with stop_on_terminate():
            return _run(args)
    except Stopped as e:  # a signal before the loop began: nothing was served
        print(f"hiball serve: stopped by {e} before serving began", file=sys.stderr)
        return 0


def _serve_device(args: argparse.Namespace, server: VrpnServer, web: WebServer | None) -> dict[str, Any]:
    """Serve a non-simulated device (``--device tcp://`` or ``replay:``)."""
    names = None
    print(
        f"hiball serve: VRPN {args.vrpn_device}@{args.host}:{server.port} from {args.device}"
        + (f"; viewer {web.url}" if web is not None else "")
        + f" for up to {args.duration:g} s (Ctrl-C stops)",
        file=sys.stderr,
        flush=True,
    )
    tracker = json.dumps(lab_mod.tracker_config(seed=int(args.seed))) if not args.device.startswith("replay:") else None
    summary: dict[str, Any] = dict(run_device(
        args.device,
        tracker,
        json.dumps(lab_mod.run_options(duration_s=float(args.duration), seed=int(args.seed))),
        server=server,
        web=web,
        ball_names=names,
        display_rate_hz=float(args.display_rate),
        record=args.record,
        camera_file=args.camera_file,
        real_time=True,
        **({"site": args.site_info["dir"]} if args.site_info is not None else {}),
        **({"foxglove": args.foxglove_server} if args.foxglove_server is not None else {}),
        predict_ms=None if args.predict_ms is None else float(args.predict_ms),
    ))
    site_balls = args.site_info["balls"] if args.site_info is not None else None
    summary["balls"] = [
        {"sensor": i, "name": site_balls[i]["name"] if site_balls else f"ball{i}", "path": None} for i in range(int(summary["balls"]))
    ]
    add_predicted_sensors(summary, args.predict_ms)
    return summary


def predict_ms_value(text: str) -> float:
    """An argparse ``type`` for ``--predict-ms``: one look-ahead in ms (see
    :func:`hiball.commands.simulate.predict_ms_list`)."""
    from .simulate import predict_ms_list

    values = predict_ms_list(text)
    if len(values) != 1:
        raise argparse.ArgumentTypeError(f"{text!r}: give one look-ahead")
    return values[0]


def add_predicted_sensors(summary: dict[str, Any], predict_ms: float | None) -> None:
    """With ``--predict-ms``: each ball's ``predicted_sensor`` and the look-ahead in the summary."""
    if predict_ms is None:
        return
    off = predicted_sensor_offset()
    for b in summary["balls"]:
        b["predicted_sensor"] = int(b["sensor"]) + off
    summary["predict_ms"] = float(predict_ms)


def _run(args: argparse.Namespace) -> int:
    if args.device != "sim":
        from .simulate import sim_only_options

        sim_only = sim_only_options(args, ("--camera", "--layout", "--balls"))
        if sim_only:
            print(f"hiball serve: error: {sim_only}: only with --device sim (the simulated lab); --device {args.device} would ignore it", file=sys.stderr)
            return 2
    if args.device != "sim" and args.camera_file is not None and not args.device.startswith("tcp://"):
        print("hiball serve: error: --camera-file: only with --device tcp:// (a replay uses the recorded camera models)", file=sys.stderr)
        return 2
    if args.device == "sim":
        try:
            balls = parse_balls(args.path, args.balls)
        except ValueError as e:
            print(f"hiball serve: error: {e}", file=sys.stderr)
            return 2
        if args.camera_file is not None:
            print("hiball serve: error: --camera-file: only with --device tcp://", file=sys.stderr)
            return 2
    server = VrpnServer(args.host, args.vrpn_port, args.vrpn_device)
    web = None
    args.foxglove_server = None
    try:
        web = WebServer(args.host, args.http_port, args.allow_origin) if args.viewer else None
        if args.foxglove_port is not None:
            args.foxglove_server = FoxgloveServer(args.host, args.foxglove_port)
            print(f"hiball serve: Foxglove WebSocket ws://{args.host}:{args.foxglove_server.port} (in the Foxglove app: open connection, Foxglove WebSocket)", file=sys.stderr, flush=True)
        port = server.port
        if args.device != "sim":
            summary = _serve_device(args, server, web)
        else:
            summary = _serve_sim(args, balls, server, web)
        summary["server"] = server.stats()
        if web is not None:
            summary["web"] = web.stats()
            summary["http_port"] = web.port
        if args.foxglove_server is not None:
            summary["foxglove_port"] = args.foxglove_server.port
    finally:
        server.shutdown()
        if web is not None:
            web.shutdown()
        if args.foxglove_server is not None:
            args.foxglove_server.shutdown()
    if isinstance(summary.get("leds"), str):
        summary["leds"] = json.loads(summary["leds"])
    summary["vrpn_port"] = port
    if args.json:
        print(json.dumps(summary))
    else:
        s = summary["server"]
        stopped = " (stopped early)" if summary["stopped"] else ""
        line = (
            f"served {summary['sim_duration_s']:.2f} s{stopped}{served_note(summary, args.duration)}: {summary['published']} estimates published "
            f"({summary['unlocked']} withheld while not in lock), lag at most {1e3 * summary['max_lag_s']:.1f} ms; "
            f"VRPN: {s['clients_total']} client(s), {s['reports_dropped']} reports dropped for slow clients"
        )
        if web is not None:
            w = summary["web"]
            line += f"; viewer: {w['ws_clients_total']} client(s), {w['ws_clients_dropped']} dropped"
        print(line)
        first = summary.get("first_locked_s")
        lock = f"first pose in lock {first:.3f} s after the start" if first is not None else "never in lock"
        truth = "" if summary.get("truth") else "; no truth on this device, so no error is scored"
        print(f"{lock}; {summary['acquisitions']} acquisition(s){truth}")
        if "leds" in summary:
            led = json.loads(summary["leds"]) if isinstance(summary["leds"], str) else summary["leds"]
            print(
                f"LED database: {led['saved']} saved, {led['rejected']} set aside as worse, {led['skipped_unlocked']} skipped (a ball updated it out of lock)"
                + (f"; last rejection: {led['last_rejection']}" if led.get("last_rejection") else "")
            )
        if "record" in summary:
            r = summary["record"]
            print(f"recorded {r['measurements']} measurements, {r['estimates']} estimates, {r['led_snapshots']} LED snapshots to {args.record} ({r['bytes'] / 1e6:.1f} MB)")
    return 0


def served_note(summary: dict[str, Any], asked_s: float) -> str:
    """Why the session served longer than ``--duration`` (see :func:`hiball.commands.simulate.served_note`)."""
    from .simulate import SERVED_TOLERANCE_S

    if float(summary["sim_duration_s"]) > float(asked_s) + SERVED_TOLERANCE_S:
        return f" (asked {asked_s:g} s: an acquisition under way then ran on until it ended)"
    return ""


def _serve_sim(args: argparse.Namespace, balls: list[tuple[str, str]], server: VrpnServer, web: WebServer | None) -> dict[str, Any]:
    names = [n for n, _ in balls]
    paths = [p for _, p in balls]
    site = args.site_info
    ceiling = args.site_ceiling if args.site_ceiling is not None else args.layout_ceiling
    lab_kw: dict[str, Any] = {} if ceiling is None else {"ceiling": ceiling}
    if site is not None and site["simulation"].get("led_error_sigma_m") is not None:
        lab_kw["led_error_sigma_m"] = site["simulation"]["led_error_sigma_m"]
    the_lab, path_info = lab_mod.build_lab(path=paths if len(paths) > 1 else paths[0], duration_s=args.duration, seed=args.seed, up_axis=args.up_axis, **lab_kw)
    from .simulate import placement_warnings

    for line in placement_warnings(path_info):
        print(f"warning: {line}", file=sys.stderr, flush=True)
    duration = min(float(args.duration), float(the_lab.duration_s))
    sensors = ", ".join(f"sensor {i} = {n} ({p})" for i, (n, p) in enumerate(balls))
    if args.predict_ms is not None:
        off = predicted_sensor_offset()
        sensors += "; predicted " + f"{args.predict_ms:g} ms ahead: " + ", ".join(f"sensor {i + off} = {n}" for i, (n, _) in enumerate(balls))
    viewer = f"; viewer {web.url}" if web is not None else ""
    print(
        f"hiball serve: VRPN {args.vrpn_device}@{args.host}:{server.port} ({sensors}){viewer} for {duration:g} s (Ctrl-C stops)",
        file=sys.stderr,
        flush=True,
    )
    summary: dict[str, Any] = dict(serve_simulation(
        the_lab,
        server,
        json.dumps(lab_mod.tracker_config(**dict(site["tracker"] if site is not None else {}, seed=int(args.seed)))),
        json.dumps(lab_mod.run_options(duration_s=duration, seed=int(args.seed), **({"camera": args.camera} if args.camera else {}), **({"start_from_truth": True} if args.start_from_truth else {}))),
        record=args.record,
        web=web,
        ball_names=names,
        display_rate_hz=float(args.display_rate),
        **({"site": site["dir"]} if site is not None else {}),
        **({"foxglove": args.foxglove_server} if args.foxglove_server is not None else {}),
        predict_ms=None if args.predict_ms is None else float(args.predict_ms),
    ))
    summary["balls"] = [{"sensor": i, "name": n, "path": p} for i, (n, p) in enumerate(balls)]
    add_predicted_sensors(summary, args.predict_ms)
    return summary
