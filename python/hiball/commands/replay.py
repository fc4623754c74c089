"""``hiball replay FILE.mcap [--tuning FILE] [--json]``: re-run the filter on a recording's
measurements and compare its estimates with the recorded ones. With the
recorded tuning every estimate must come out bit for bit the same; with another the report gives
the position and orientation RMS and maximum differences."""

from __future__ import annotations

import argparse
import json
import math
from typing import Any

from .. import record


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "replay",
        help="re-run the filter on a recording (hiball serve --record) and compare the estimates",
        description=(
            "Re-run the tracker on a recording's measurements (hiball serve --record FILE.mcap) and compare every "
            "estimate with the recorded one: with the recorded tuning they must be bit for bit the same (else exit 1); "
            "with --tuning the report says how far they moved. A recording that started from nothing is served again "
            "as a device, acquisition included."
        ),
    )
    p.add_argument("file", metavar="FILE.mcap", help="the recording")
    p.add_argument("--tuning", default=None, metavar="FILE", help="tracker configuration overrides from a tuning file (hiball tune --out FILE), applied over the recorded configuration")
    p.add_argument("--strict", action="store_true", help="refuse a recording that was cut short (by default what it holds is replayed)")
    p.add_argument("--json", action="store_true", help="print the report as one JSON object")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    report = record.replay(args.file, tuning=args.tuning, allow_truncated=not args.strict)
    summary: dict[str, Any] = {k: v for k, v in report.items() if not k.startswith("replayed_")}
    summary["file"] = args.file
    summary["tuning"] = args.tuning
    n, same = summary["estimates"], summary["identical"]
    if args.json:
        print(json.dumps(summary))
    else:
        if summary["truncated"]:
            print(f"warning: {summary['truncated']}")
        verdict = "every estimate identical, bit for bit" if n == same else f"{n - same} of {n} estimates differ (first at t = {summary['first_difference_t_s']:.4f} s)"
        print(f"replayed {summary['measurements']} measurements, {n} estimates: {verdict}")
        if n != same:
            print(
                f"  position    RMS {1e3 * summary['position_rms_m']:.3f} mm, max {1e3 * summary['position_max_m']:.3f} mm\n"
                f"  orientation RMS {math.degrees(summary['orientation_rms_rad']):.4f} deg, max {math.degrees(summary['orientation_max_rad']):.4f} deg\n"
                f"  step kind changed {summary['kind_changed']} times; in lock {summary['locked_replayed']} (recorded {summary['locked_recorded']})"
            )
    # Same tuning must reproduce the recording exactly; a mismatch then is a failure.
    if not summary["config_changed"] and n != same:
        return 1
    return 0
