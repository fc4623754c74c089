"""``hiball calibrate``: bench-top calibration of a HiBall on the simulated goniometer (paper §5.1).

    hiball calibrate --out camera.json --seed 1 --json
    hiball simulate --path walk --duration 60 --seed 1 --camera-file camera.json

The unit calibrated is the one the simulated lab of the same ``--seed`` holds (ball 0's true
optics), so ``hiball simulate --seed N --camera-file`` tracks with its own calibration. Reports
the ray error against the true optics on fresh rays (arc-seconds RMS and max) of the pinhole part
alone and of the whole model (with the 25×25 tables), beside the same for the model fitted from
the truth directly (``--camera true-optics``), and the wall time. With the default bench settings
the file is the very model ``hiball simulate --seed N`` tracks with by default (``--camera bench``).
"""

from __future__ import annotations

import argparse
import json
import sys
import time

from ._checks import input_file, load_layout, output_file
from .. import calibrate as cal
from .. import lab as lab_mod
from ..ball import CameraModel, HiBall
from .simulate import _fmt, jsonable, positive_float, seed_int


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "calibrate",
        help="bench-top calibration of the HiBall's 26 views on a simulated goniometer (§5.1)",
        description="Calibrate the lab's HiBall on a simulated goniometer (paper §5.1): each view sampled "
        "every 6 arc-minutes, 100 noisy measurements per ray, a 3x4 matrix by linear least squares and a "
        "25x25 deviation table fitted through the runtime lookup; writes the camera model file the tracker loads.",
    )
    p.add_argument("--out", required=True, type=output_file, metavar="FILE", help="write the camera model (JSON) here")
    p.add_argument("--seed", type=seed_int, default=1, metavar="N", help="the lab seed whose unit is calibrated (default: 1); also seeds the bench's noise")
    p.add_argument("--repeats", type=int, default=None, metavar="N", help="measurements averaged per ray (default: 100, §5.1)")
    p.add_argument("--spacing-arcmin", type=positive_float, default=None, metavar="X", help="ray spacing, arc-minutes (default: 6, §5.1)")
    p.add_argument("--led-distance-m", type=positive_float, default=None, nargs="+", metavar="M", help="LED distance(s) from the ball, m (default: 3; two or more fit the full DLT)")
    p.add_argument("--goniometer-arcsec", type=float, default=None, metavar="X", help="goniometer precision per axis, arc-seconds (default: 6, §5.1)")
    p.add_argument("--layout", type=input_file, default=None, metavar="FILE.toml", help="ceiling layout file (default: the built-in UNC lab)")
    p.add_argument("--no-progress", dest="progress", action="store_false", help="no progress bar")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.repeats is not None and args.repeats < 1:
        raise ValueError(f"--repeats must be >= 1, got {args.repeats}")
    # The camera file's identity is the unit's, which has no ceiling: only the lab changes.
    ceiling = load_layout(args.layout)  # a bad layout file fails here, before any work

    started = time.perf_counter()
    the_lab, _ = lab_mod.build_lab(path="stationary", duration_s=1.0, seed=args.seed, ceiling=ceiling)
    optics = the_lab.true_optics(0)
    ball = HiBall.design()
    given = {"repeats": args.repeats, "spacing_arcmin": args.spacing_arcmin, "goniometer_sigma_arcsec": args.goniometer_arcsec, "led_distances_m": args.led_distance_m}
    kw = {k: v for k, v in given.items() if v is not None}
    cfg = cal.BenchConfig(seed=cal.lab_bench_config(args.seed).seed, **kw)
    if args.progress and sys.stderr.isatty():
        print("calibrating 26 views on the simulated bench ...", file=sys.stderr, flush=True)
    from ._checks import interruptible

    result = interruptible(cal.calibrate, optics, cfg, ball)  # on a helper thread: Ctrl-C stops it at once
    # The file records what it belongs to: this lab seed's ball 0.
    from .. import _hiball
    from ..fileio import write_text_atomic
    from ..site import stamp_identity

    write_text_atomic(args.out, stamp_identity(result.model.to_json(), _hiball.identity_for_unit(_hiball.simulated_unit(int(args.seed), 0), int(args.seed)), args.out))
    truth_fit = CameraModel.from_true_optics(optics)
    errs = {
        "bench_pinhole": cal.ray_errors_arcsec(result.model.without_tables(), optics, ball),
        "bench": cal.ray_errors_arcsec(result.model, optics, ball),
        "from_truth_pinhole": cal.ray_errors_arcsec(truth_fit.without_tables(), optics, ball),
        "from_truth": cal.ray_errors_arcsec(truth_fit, optics, ball),
        "design_pinhole": cal.ray_errors_arcsec(CameraModel.pinhole(), optics, ball),
    }
    out = {
        "out": args.out,
        "seed": args.seed,
        "layout": args.layout,
        "views": 26,
        "rays_per_view_min": min(result.samples_per_view),
        "rays_per_view_max": max(result.samples_per_view),
        "rays_total": sum(result.samples_per_view),
        "repeats": cfg.repeats,
        "measurements": sum(result.samples_per_view) * cfg.repeats,
        "spacing_arcmin": cfg.spacing_arcmin,
        "led_distances_m": list(cfg.led_distances_m),
        "goniometer_sigma_arcsec": cfg.goniometer_sigma_arcsec,
        "sensor_std_arcsec_per_measurement": sum(result.sensor_std_arcsec) / 26,
        "ray_error_before_table_rms_arcsec": errs["bench_pinhole"]["rms"],
        "ray_error_before_table_max_arcsec": errs["bench_pinhole"]["max"],
        "ray_error_after_table_rms_arcsec": errs["bench"]["rms"],
        "ray_error_after_table_max_arcsec": errs["bench"]["max"],
        "ray_errors_arcsec": errs,
        "ray_error_test": f"{errs['bench']['rays']} fresh rays at 1.5 and 3 m, the noise-free true image through the model vs the true LED",
        "fit_seconds": result.wall_seconds,
        "wall_seconds": time.perf_counter() - started,
    }
    if args.json:
        print(json.dumps(jsonable(out), allow_nan=False))
    else:
        rows = [
            ("unit", f"lab seed {args.seed}, ball 0"),
            ("bench", f"{out['rays_total']:,} rays ({out['rays_per_view_min']}-{out['rays_per_view_max']} per view) x {cfg.repeats} = {out['measurements']:,} measurements; LED at {', '.join(f'{d:g}' for d in cfg.led_distances_m)} m; goniometer {cfg.goniometer_sigma_arcsec:g}\""),
            ("sensor noise", f"{_fmt(out['sensor_std_arcsec_per_measurement'], 1)}\" per measurement (RMS over views)"),
        ]
        for key, name in (("bench_pinhole", "bench, 3x4 only"), ("bench", "bench, 3x4 + table"), ("from_truth_pinhole", "from truth, 3x4 only"), ("from_truth", "from truth, 3x4 + table"), ("design_pinhole", "design pinhole")):
            e = errs[key]
            rows.append((f"ray error {name}", f"RMS {_fmt(e['rms'], 2)}\", max {_fmt(e['max'], 1)}\" (primary {_fmt(e['rms_primary'], 2)}\", secondary {_fmt(e['rms_secondary'], 2)}\")"))
        rows += [("wall time", f"{_fmt(out['wall_seconds'], 1)} s (bench and fit {_fmt(out['fit_seconds'], 1)} s)"), ("wrote", args.out)]
        w = max(len(k) for k, _ in rows)
        print("\n".join(f"{k:<{w}}  {v}" for k, v in rows))
    sys.stdout.flush()
    return 0
