#!/usr/bin/env bash
# Fuzzes the running service from its own OpenAPI document with schemathesis (property-based, from PyPI):
# schema-valid requests must be accepted, every status must be documented, every response must match its
# schema, and nothing may answer 5xx. Starts `target/debug/gearuq serve` (build it first: `cargo build`) on a
# free loopback port with a temporary SQLite database, runs a bounded number of examples per operation within a
# time budget, stops the service, and exits non-zero on any failure.
#
# Cheap jobs: the fuzzer submits many, and one worker runs them, so the service runs with small job limits.
# The served document states the limits of the process that serves it (src/api/openapi.rs), so the fuzzer
# generates only jobs within them. The time grid limit keeps the default grid (100 x 100 steps) valid.
#
# Environment: FUZZ_MAX_EXAMPLES (per operation and phase, default 150), FUZZ_TIMEOUT (seconds for the whole
# schemathesis run, default 170: past it the run fails), FUZZ_SEED (a fixed seed reproduces a run).
set -euo pipefail
cd "$(dirname "$0")/.."
SCHEMATHESIS_VERSION=4.32.5
VENV=target/fuzz-venv
BIN=target/debug/gearuq

[ -x "$BIN" ] || { echo "fuzz-openapi: $BIN is missing; run cargo build first" >&2; exit 2; }
if ! "$VENV/bin/schemathesis" --version 2>/dev/null | grep -q "$SCHEMATHESIS_VERSION"; then
  echo "== installing schemathesis $SCHEMATHESIS_VERSION into $VENV"
  python3 -m venv "$VENV"
  "$VENV/bin/pip" install --quiet --disable-pip-version-check "schemathesis==$SCHEMATHESIS_VERSION"
fi

work="$(mktemp -d)"
port="$(python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')"
base="http://127.0.0.1:$port"
"$BIN" serve --addr "127.0.0.1:$port" --database-url "sqlite://$work/fuzz.db" --workers 1 --log warn \
  --max-steps 10000 --max-samples 20 --max-sample-steps 1000000 --max-galerkin-size 64 \
  --max-queue-depth 100000 --shutdown-grace-secs 2 >"$work/serve.log" 2>&1 &
server=$!
stop() {
  kill -TERM "$server" 2>/dev/null || true
  wait "$server" 2>/dev/null || true
  rm -rf "$work"
}
trap stop EXIT

healthy() { python3 -c 'import sys, urllib.request; urllib.request.urlopen(sys.argv[1], timeout=2)' "$base/healthz" 2>/dev/null; }
for _ in $(seq 100); do healthy && break; sleep 0.1; done
healthy || { echo "fuzz-openapi: the service did not start" >&2; cat "$work/serve.log" >&2; exit 1; }

# One finished job whose result routes are fuzzed (their outputs= and max_points= views, ETags, CSV); the
# jobs the fuzzer submits itself are mostly still queued when it follows the links to their results.
job="$(python3 - "$base" <<'PY'
import json, sys, time, urllib.request
base = sys.argv[1]
spec = {"time": {"mesh_periods": 4, "steps_per_period": 40},
        "uncertain": [{"parameter": "wheel_radius", "distribution": {"kind": "normal", "mean": 1.0, "std": 0.05}}],
        "solvers": [{"method": "pc", "order": 2}, {"method": "mc", "samples": 20, "seed": 1}], "outputs": ["x1", "y1"]}
request = urllib.request.Request(f"{base}/v1/jobs", json.dumps(spec).encode(), {"Content-Type": "application/json"})
job = json.load(urllib.request.urlopen(request))["id"]
for _ in range(600):
    if json.load(urllib.request.urlopen(f"{base}/v1/jobs/{job}"))["status"] == "succeeded":
        print(job)
        break
    time.sleep(0.1)
PY
)"
[ -n "$job" ] || { echo "fuzz-openapi: the seed job did not succeed" >&2; cat "$work/serve.log" >&2; exit 1; }
cat >"$work/schemathesis.toml" <<TOML
# An event stream is read to its first event, then closed (a queued job's stream lasts until the job ends).
max-stream-events = 1

[[operations]]
include-path-regex = '^/v1/jobs/\{id\}/result'
parameters = { "path.id" = "$job" }
TOML

echo "== schemathesis against $base"
status=0
# From the temporary folder, so that schemathesis's own cache (.schemathesis/) is not left in the repository.
repo="$(pwd)"
(cd "$work" && SCHEMATHESIS_HOOKS=fuzz_openapi_hooks PYTHONPATH="$repo/scripts" timeout "${FUZZ_TIMEOUT:-170}" "$repo/$VENV/bin/schemathesis" --config-file schemathesis.toml run "$base/openapi.json" \
  --checks not_a_server_error,status_code_conformance,content_type_conformance,response_schema_conformance,response_headers_conformance,positive_data_acceptance \
  --mode positive \
  --max-examples "${FUZZ_MAX_EXAMPLES:-150}" \
  --request-timeout 20 \
  --workers 2 \
  ${FUZZ_SEED:+--seed "$FUZZ_SEED"} \
  --no-color) || status=$?
if grep -q "panicked" "$work/serve.log"; then
  echo "fuzz-openapi: the service logged a panic:" >&2
  grep -B2 -A5 "panicked" "$work/serve.log" >&2
  status=1
fi
exit "$status"
