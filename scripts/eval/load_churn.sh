#!/usr/bin/env bash
# The VRPN server under load and churn against an unloaded run of the same length: 100 clients
# connecting and leaving at random, 100 idle connections held, garbage on TCP, junk and
# call-back-flood datagrams on UDP (loopback only; everything stops by itself). Prints, per
# window and overall: estimate rate, tracking-loop lag p99, arrival-to-socket latency p99,
# the server process's threads and resident memory.
# Usage: scripts/eval/load_churn.sh [SECONDS [WINDOW_SECONDS [--workers N]]]  (default 600 s per
# run, so 20 minutes in all; --workers: the VRPN server's runtime threads)
set -euo pipefail
cd "$(dirname "$0")/../.."
cargo run --release -q -p hiball-eval --example load_churn -- --duration "${1:-600}" --window "${2:-10}" "${@:3}"
