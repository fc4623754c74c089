"""Size and speed of a recording (``hiball serve --record``): MB/s per ball, bytes per estimate
(and what that makes at 4,000 estimates/s per ball), and the speed of reading, replaying and
writing it, measured in one run.

    python scripts/eval/recording_size.py [--duration 10] [--balls 2]

1. Serves the simulated lab in real time (``--start-from-truth``, so the run can be replayed
   with its measurements) and records it; the size is the file's over the served time.
2. Reads it back (``record.read``) and replays it through the filter (``record.replay``), best
   of three, as estimates per second.
3. Writing: the recording served again as a device as fast as it goes (``run_device("replay:...",
   real_time=False)``), with and without ``record=``; the difference is the recorder's cost.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time

from hiball import _hiball, cli, record


def best_of(n: int, f) -> float:  # type: ignore[no-untyped-def]
    best = float("inf")
    for _ in range(n):
        t = time.perf_counter()
        f()
        best = min(best, time.perf_counter() - t)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=10.0, help="served seconds (default 10)")
    ap.add_argument("--balls", type=int, default=2, help="HiBalls served (default 2)")
    ap.add_argument("--path", default="walk", help="motion path (default walk)")
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        src = os.path.join(d, "session.mcap")
        argv = ["serve", "--path", a.path, "--duration", str(a.duration), "--balls", str(a.balls), "--start-from-truth", "--vrpn-port", "0", "--no-viewer", "--record", src, "--json"]
        import contextlib
        import io

        out = io.StringIO()
        with contextlib.redirect_stdout(out):
            assert cli.main(argv) == 0
        size = os.path.getsize(src)
        rec = record.read(src)
        n_est = len(rec["t_s"])
        per_ball_s = a.duration * a.balls
        bytes_per_est = size / n_est
        print(f"recording: {size / 1e6:.2f} MB, {n_est} estimates, {rec['measurements']} measurements over {a.duration:g} s x {a.balls} balls")
        print(f"  {size / per_ball_s / 1e6:.3f} MB/s per ball at {n_est / per_ball_s:.0f} estimates/s per ball")
        print(f"  {bytes_per_est:.1f} bytes per estimate (all channels): {bytes_per_est * 4000 / 1e6:.3f} MB/s per ball at 4,000 estimates/s")
        t_read = best_of(3, lambda: record.read(src))
        t_replay = best_of(3, lambda: record.replay(src))
        rep = record.replay(src)
        print(f"read:   {n_est / t_read:,.0f} estimates/s ({t_read:.3f} s)")
        print(f"replay: {n_est / t_replay:,.0f} estimates/s ({t_replay:.3f} s), identical {rep['identical']}/{rep['estimates']}")
        opts = json.dumps({"duration_s": 1e9})

        def serve_again(rec_path: str | None) -> None:
            if rec_path is not None and os.path.exists(rec_path):
                os.remove(rec_path)
            _hiball.run_device("replay:" + src, None, opts, record=rec_path, real_time=False)

        again = os.path.join(d, "again.mcap")
        t_plain = best_of(3, lambda: serve_again(None))
        t_rec = best_of(3, lambda: serve_again(again))
        print(f"write:  the loop on the recording as a device, {n_est / t_plain:,.0f} estimates/s without recording, {n_est / t_rec:,.0f} with; the recorder costs {(t_rec - t_plain) / n_est * 1e6:.2f} us per estimate")
        print(f"  written again: {os.path.getsize(again) / 1e6:.2f} MB")


if __name__ == "__main__":
    main()
