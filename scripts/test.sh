#!/usr/bin/env bash
# Every test: the Rust suites (unit, numerics, service integration through real HTTP) and the dashboard's
# end-to-end test in headless Chromium (which installs Debian's chromium and its npm packages if missing).
set -euo pipefail
cd "$(dirname "$0")/.."
cargo test --locked
GEARUQ_BIN="$(pwd)/target/debug/gearuq" bash tests/e2e/run.sh
