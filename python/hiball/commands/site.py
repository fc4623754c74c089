"""``hiball site``: make and check a site, the directory a real installation keeps on disk.

    hiball site init mysite [--layout FILE] [--balls N] [--seed N] [--force]
    hiball site show mysite [--json]
    hiball serve --site mysite
    hiball simulate --site mysite

``init`` makes a site for the simulated lab: the ceiling, one to four HiBalls each calibrated on
the simulated bench (§5.1), the shipped tuning, and ``site.toml`` describing them (every key:
``crates/hiball-io/data/example_site.toml``). ``show`` checks every file of a site and
summarises it; a bad file is one error line naming the file, the line and the key (exit 2).
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from .. import site as site_mod
from .simulate import seed_int


def _balls(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number of HiBalls") from None
    if not 1 <= v <= site_mod.MAX_BALLS:
        raise argparse.ArgumentTypeError(f"{v} HiBalls: a CIB serves 1 to {site_mod.MAX_BALLS} (§4.3)")
    return v


def _repeats(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"{v} must be >= 1")
    return v


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser("site", help="make or check a site: the directory an installation keeps (layout, calibrations, LED database, tuning, options)", description=__doc__.split("\n\n")[0])
    ssub = p.add_subparsers(dest="site_command", required=True, metavar="SUBCOMMAND")
    i = ssub.add_parser("init", help="make a site for the simulated lab, calibrating each ball on the simulated bench")
    i.add_argument("dir", metavar="DIR", help="the site directory to make (must be empty or absent unless --force)")
    i.add_argument("--layout", default=None, metavar="FILE", help="the ceiling layout file (TOML; default: the built-in UNC lab)")
    i.add_argument("--balls", type=_balls, default=1, metavar="N", help="HiBalls (1-4; default: 1)")
    i.add_argument("--seed", type=seed_int, default=1, metavar="N", help="seed of the simulated lab: its LED errors and its units' optics (default: 1)")
    i.add_argument("--repeats", type=_repeats, default=None, metavar="N", help="bench measurements averaged per ray (default: the bench's, 100, §5.1)")
    i.add_argument("--force", action="store_true", help="replace a non-empty DIR")
    i.add_argument("--no-progress", dest="progress", action="store_false", help="no progress bar")
    i.add_argument("--json", action="store_true", help="print the site's summary as one JSON object")
    i.set_defaults(func=run_init)
    s = ssub.add_parser("show", help="check every file of a site and summarise it")
    s.add_argument("dir", metavar="DIR", help="the site directory")
    s.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    s.set_defaults(func=run_show)


def _print_summary(s: dict[str, Any], out_json: bool) -> None:
    for w in s.get("warnings", []):
        print(f"hiball site: warning: {w}", file=sys.stderr)
    if out_json:
        print(json.dumps(s))
        return
    c = s["ceiling"]
    sim = s.get("simulation")
    srv = s["server"]
    leds = s["leds"]
    rows = [
        ("site", f"{s['name']} ({s['file']})"),
        ("ceiling", f"{c['name']}: {c['leds']:,} LEDs at {c['height_m']:g} m ({s['layout']}; digest {c['layout_digest']})"),
        ("lab", f"simulated, seed {sim['seed']}" if sim else "real hardware"),
    ]
    for i, b in enumerate(s["balls"]):
        rows.append((f"ball {i}", f"{b['name']}: unit {b['unit']}, camera {b['camera']}" + (f", path {b['path']}" if b.get("path") else "")))
    rows += [
        ("tuning", s["tuning"] or "none (the defaults)"),
        ("server", f"VRPN {srv['vrpn_device']}@{srv['host']}:{srv['vrpn_port']}" + (f", viewer http://{srv['host']}:{srv['http_port']}/" if srv["viewer"] else ", no viewer")),
        ("LED database", f"{leds['file']} ({'present' if leds['exists'] else 'none yet: starts from the design positions'}); saved every {leds['options']['save_interval_s']:g} s and at exit, {leds['options']['history']} kept in history"),
    ]
    w = max(len(k) for k, _ in rows)
    print("\n".join(f"{k:<{w}}  {v}" for k, v in rows))


def run_init(args: argparse.Namespace) -> int:
    from .. import calibrate as cal

    bench = cal.BenchConfig() if args.repeats is None else cal.BenchConfig(repeats=args.repeats)
    progress = None
    if args.progress and sys.stderr.isatty():
        from tqdm import tqdm

        progress = lambda it: tqdm(it, total=26, desc="bench views", unit="view", file=sys.stderr)  # noqa: E731
    from ._checks import interruptible

    # On a helper thread, so that Ctrl-C stops the calibrations at once (nothing is made current:
    # the site is built in a temporary directory and renamed into place only when complete).
    summary = interruptible(site_mod.init, args.dir, layout=args.layout, balls=args.balls, seed=args.seed, force=args.force, bench=bench, progress=progress)
    _print_summary(summary, args.json)
    if not args.json:
        print(f"{'wrote':<12}  {summary['dir']}")
    return 0


def run_show(args: argparse.Namespace) -> int:
    _print_summary(site_mod.load(args.dir), args.json)
    return 0
