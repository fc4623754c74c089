"""``hiball analyze``: noise analysis of a TUM estimate (paper §6.1.2), with the truth if known.

    hiball simulate --path walk --duration 20 --out run1
    hiball analyze run1/estimate.tum run1/truth.tum --json --plot run1/psd.png

Prints the stationary standard deviation, the 2 Hz high-pass noise and the Welch power spectral
density's level above the cut (:mod:`hiball.analysis`); ``--plot FILE`` writes the spectrum.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from .. import analysis, metrics, motion
from ..fileio import check_output_set
from ._checks import input_file, output_file
from .simulate import _fmt, jsonable, positive_float


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "analyze",
        help="noise of a TUM estimate: stationary std, 2 Hz high-pass, Welch PSD",
        description="Noise analysis of a pose estimate (paper §6.1.2): the standard deviation when "
        "stationary, the 2 Hz high-pass while moving and the power spectral density by Welch's method.",
    )
    p.add_argument("estimate", type=input_file, metavar="estimate.tum", help="the tracker's estimates (TUM: t tx ty tz qx qy qz qw)")
    p.add_argument("truth", nargs="?", type=input_file, default=None, metavar="truth.tum", help="the truth (simulation), read at the estimates' times")
    still = p.add_mutually_exclusive_group()
    still.add_argument("--stationary", dest="stationary", action="store_const", const=True, default=None, help="the ball was held still (default: detected)")
    still.add_argument("--moving", dest="stationary", action="store_const", const=False, help="the ball was moving")
    p.add_argument("--cutoff-hz", type=positive_float, default=metrics.HIGHPASS_CUTOFF_HZ, metavar="HZ", help="high-pass cut, Hz (default: 2, §6.1.2)")
    p.add_argument("--plot", type=output_file, default=None, metavar="FILE.png", help="write the PSD plot here")
    p.add_argument("--psd", action="store_true", help="include the spectrum arrays in the JSON")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    p.set_defaults(func=run)


def _identity_of(path: str) -> dict[str, Any] | None:
    """The identity a hiball trajectory file records in its ``# identity: {json}`` header line."""
    with open(path, encoding="utf-8", errors="replace") as f:
        for _, line in zip(range(20), f):
            if line.startswith("# identity: "):
                try:
                    found = json.loads(line[len("# identity: "):])
                except ValueError:
                    return None
                return found if isinstance(found, dict) else None
            if not line.startswith("#"):
                break
    return None


def run(args: argparse.Namespace) -> int:
    # files of an --out folder must come from one finished run (its manifest.json)
    for f in (args.estimate, args.truth):
        if f:
            check_output_set(f)
    est = motion.read_tum(args.estimate)
    truth = motion.read_tum(args.truth) if args.truth else None
    try:
        report = analysis.analyze(est, truth, stationary=args.stationary, cutoff_hz=args.cutoff_hz)
    except ValueError as e:  # about the record as a whole: name its file
        raise ValueError(f"{args.estimate}: {e}") from None
    if args.plot:
        # The plot belongs to what the estimate file says it belongs to (its `# identity:` line).
        from ..fileio import stamped

        with stamped(_identity_of(args.estimate)):
            analysis.write_psd_plot(report, args.plot)
        report["plot"] = args.plot
    if not args.psd:
        report.pop("psd")
    report["files"] = {"estimate": args.estimate, "truth": args.truth}
    if args.json:
        print(json.dumps(jsonable(report), allow_nan=False))
    else:
        rows = [
            ("estimate", f"{args.estimate} ({report['samples']} poses after {report['settle_s']:g} s, {_fmt(report['rate_hz'], 0)} Hz)" + (f", truth {args.truth}" if args.truth else "")),
            ("motion", "stationary" if report["stationary"] else "moving"),
            (f"high-pass {args.cutoff_hz:g} Hz", f"{_fmt(report['highpass_position_mm'], 4)} mm, {_fmt(report['highpass_orientation_deg'], 4)} deg ({report['highpass_method']})"),
            (
                "noise (§6.1.2)",
                f"{_fmt(report['noise_position_std_mm'], 4)} mm, {_fmt(report['noise_orientation_std_deg'], 4)} deg "
                + ("(the plain std, as the ball is still" if report["stationary"] else f"(the {args.cutoff_hz:g} Hz high-pass, as the ball moves")
                + "; the paper: 0.2 mm, 0.03 deg)",
            ),
            (f"PSD above {args.cutoff_hz:g} Hz", f"{_fmt(report['psd_position_mm2_per_hz_above_cutoff'], 3)} mm²/Hz, {_fmt(report['psd_orientation_deg2_per_hz_above_cutoff'], 3)} deg²/Hz (Welch)"),
        ]
        if report["stationary_std_of"] in ("tracking error", "estimates"):
            rows.insert(2, (f"std of the {report['stationary_std_of']}", f"{_fmt(report['stationary_std_position_mm'], 4)} mm, {_fmt(report['stationary_std_orientation_deg'], 4)} deg"))
        if "position_rmse_mm" in report:
            rows.append(("tracking error", f"RMSE {_fmt(report['position_rmse_mm'])} mm, {_fmt(report['orientation_rmse_deg'], 4)} deg"))
        if args.plot:
            rows.append(("wrote", args.plot))
        w = max(len(k) for k, _ in rows)
        print("\n".join(f"{k:<{w}}  {v}" for k, v in rows))
    sys.stdout.flush()
    return 0
