#!/usr/bin/env bash
# The server's latency table: measurement arrival -> estimate bytes on each VRPN client's socket,
# p50/p99/max with 1, 4, 16 and 100 tcp:// clients on loopback (hiball-eval's bench_latency).
# Usage: scripts/eval/latency_table.sh [SECONDS_PER_ROW]  (default 5)
set -euo pipefail
cd "$(dirname "$0")/../.."
cargo run --release -q -p hiball-eval --example bench_latency -- --clients 1,4,16,100 --duration "${1:-5}"
