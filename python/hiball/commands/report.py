"""``hiball report``: a self-contained HTML report — figures and our numbers beside the paper's.

    hiball report --out hiball-report           # writes hiball-report/report.html (+ report.json)
    hiball report --out /tmp/r --duration 10 --no-coupon --json

What it runs and shows: :mod:`hiball.report`. Every figure is embedded in the one HTML file, so
it opens in any browser, offline.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

from .. import report
from ._checks import input_file, load_layout, output_folder
from .simulate import jsonable, positive_float, seed_int


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "report",
        help="a self-contained HTML report: error, noise spectra, autocalibration, coverage, innovations, the coupon",
        description="Track the built-in walk and a stationary ball in the default lab, run the coupon "
        "experiment and the coverage grid, and write one HTML file with every figure embedded and a table "
        "of our figures beside the paper's.",
    )
    p.add_argument("--out", required=True, type=output_folder, metavar="DIR", help="folder for report.html and report.json")
    p.add_argument("--duration", type=positive_float, default=report.DEFAULT_DURATION_S, metavar="S", help=f"simulated seconds per path (default: {report.DEFAULT_DURATION_S:g})")
    p.add_argument("--seed", type=seed_int, default=1, metavar="N", help="seed (default: 1)")
    p.add_argument("--grid-step", type=positive_float, default=0.5, metavar="M", help="coverage grid spacing, m (default: 0.5)")
    p.add_argument("--no-coupon", dest="coupon", action="store_false", help="leave out the coupon experiment")
    p.add_argument("--layout", type=input_file, default=None, metavar="FILE.toml", help="ceiling layout file (default: the built-in UNC lab)")
    p.add_argument("--json", action="store_true", help="print the report's numbers as one JSON object")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ._checks import interruptible

    load_layout(args.layout)  # a bad layout file fails here, before any run
    # On a helper thread, so that Ctrl-C stops the runs at once (the folder is made only when
    # the report is written).
    data = interruptible(report.build_report, args.out, duration_s=args.duration, seed=args.seed, coupon=args.coupon, grid_step_m=args.grid_step, layout=args.layout)
    if args.json:
        out = {k: v for k, v in data.items() if k not in ("figures", "html")}
        out["figures"] = sorted(data["figures"])
        print(json.dumps(jsonable(out), allow_nan=False))
    else:
        from .demo import render

        lab_name = "" if args.layout is None else f"lab on {args.layout}, "
        print(f"hiball report: {lab_name}seed {args.seed}, {args.duration:g} simulated s per path, {data['wall_seconds']:.1f} s\n")
        print(render(data["comparison"]))
        print(f"\n{len(data['figures'])} figures in {os.path.abspath(data['files']['html'])}")
    sys.stdout.flush()
    return 0
