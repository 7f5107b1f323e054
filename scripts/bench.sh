#!/usr/bin/env bash
# Service benchmarks on loopback with wrk (Debian: apt-get install -y wrk):
#   1. submissions per second (API only, --workers 0, so intake is measured without the solvers' CPU load);
#   2. latency of fetching the result of examples/paper-sigma10.json, whole and at max_points=1000.
# Usage: scripts/bench.sh [DURATION_SECONDS]   (builds with --release first)
set -euo pipefail
cd "$(dirname "$0")/.."
dur="${1:-10}"
port=18181
cargo build --release --quiet
bin=target/release/gearuq
work="$(mktemp -d)"
trap 'kill "$pid" 2>/dev/null || true; rm -rf "$work"' EXIT

wait_up() { for _ in $(seq 100); do curl -sf "http://127.0.0.1:$port/healthz" >/dev/null && return; sleep 0.1; done; exit 1; }

echo "== submissions (examples/quick.json, 2 wrk threads, 64 connections, ${dur}s, API only)"
GEARUQ_LOG=warn "$bin" serve --addr 127.0.0.1:$port --database-url "sqlite://$work/submit.db" --workers 0 \
  --max-queue-depth 100000000 & pid=$!
wait_up
wrk -t2 -c64 -d"${dur}s" -s scripts/submit.lua "http://127.0.0.1:$port/v1/jobs"
kill "$pid"; wait "$pid" || true

echo "== result of examples/paper-sigma10.json (1 connection, ${dur}s each)"
GEARUQ_LOG=warn "$bin" serve --addr 127.0.0.1:$port --database-url "sqlite://$work/result.db" --workers 1 & pid=$!
wait_up
id=$(curl -sf -H 'content-type: application/json' --data-binary @examples/paper-sigma10.json \
  "http://127.0.0.1:$port/v1/jobs" | sed -E 's/.*"id":"([^"]+)".*/\1/')
echo "job $id: waiting for it to succeed"
until curl -sf "http://127.0.0.1:$port/v1/jobs/$id" | grep -q '"status":"succeeded"'; do sleep 1; done
size=$(curl -s "http://127.0.0.1:$port/v1/jobs/$id/result" | wc -c)
echo "whole result: $size bytes"
wrk -t1 -c1 -d"${dur}s" --latency "http://127.0.0.1:$port/v1/jobs/$id/result" | grep -E "Latency|50%|90%|99%|Requests/sec"
echo "max_points=1000:"
wrk -t1 -c1 -d"${dur}s" --latency "http://127.0.0.1:$port/v1/jobs/$id/result?max_points=1000" | grep -E "Latency|50%|90%|99%|Requests/sec"
echo "restart (cold cache: the first fetch decodes from SQLite):"
kill "$pid"; wait "$pid" || true
GEARUQ_LOG=warn "$bin" serve --addr 127.0.0.1:$port --database-url "sqlite://$work/result.db" --workers 0 & pid=$!
wait_up
curl -s -o /dev/null -w "first whole fetch after restart: %{time_total} s\n" "http://127.0.0.1:$port/v1/jobs/$id/result"
