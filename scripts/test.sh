#!/usr/bin/env bash
# Every test: the Rust suites (unit, numerics, service integration through real HTTP), the store and service
# suites a second time on PostgreSQL when GEARUQ_TEST_POSTGRES_URL is set, the OpenAPI fuzzer against a live
# service (scripts/fuzz-openapi.sh, which installs schemathesis from PyPI if missing), the Python client's tests
# against the built service (in clients/python/.venv, made and filled from PyPI if missing), and the dashboard's
# end-to-end test in headless Chromium (which installs Debian's chromium and its npm packages if missing), and
# the numerics' batch-kernel tests compiled for aarch64 and run under QEMU (scripts/aarch64.sh, which installs
# Debian's rustc-web, its aarch64 standard library, the cross linker and qemu-user-static if missing).
set -euo pipefail
cd "$(dirname "$0")/.."
# The suites that stop, kill and time real server processes run on their own, one test at a time: in the
# one test binary they would otherwise share two cores with the load test, and a starved process can miss
# the timings they check.
PROCESS_SUITES=(service_crash:: service_lease:: service_multiprocess::)
cargo test --locked --workspace -- --skip service_crash:: --skip service_lease:: --skip service_multiprocess::
cargo test --locked --test it -- --test-threads=1 "${PROCESS_SUITES[@]}"
if [ -n "${GEARUQ_TEST_POSTGRES_URL:-}" ]; then
  # The suites that go through the store, again on PostgreSQL (service_multiprocess, PostgreSQL-only, ran
  # above). Each TestServer gets a fresh database on the server the URL names.
  echo "== the store and service suites on PostgreSQL"
  GEARUQ_TEST_BACKEND=postgres cargo test --locked --test it -- store_contract:: service_jobs:: \
    service_bad_input:: service_load:: service_storage_faults:: spec_fuzz:: service_delete:: service_auth:: \
    service_sweep:: service_backlash:: service_sensitivity::
  GEARUQ_TEST_BACKEND=postgres cargo test --locked --test it -- --test-threads=1 service_crash:: service_lease::
  # Each TestServer's database is named after its temporary directory, so none serves a second run: drop them
  # all (this run's, and any an interrupted run left), or repeated runs on one machine pile them up, about 8 MB
  # each. (Another run on the same server at the same time would lose its databases: run one at a time.)
  if command -v psql >/dev/null; then
    psql "$GEARUQ_TEST_POSTGRES_URL" -Atc "SELECT datname FROM pg_database WHERE datname LIKE 'gearuq\_test\_%'" |
      while read -r db; do psql "$GEARUQ_TEST_POSTGRES_URL" -qc "DROP DATABASE IF EXISTS \"$db\"" || true; done ||
      echo "could not list the test databases to drop them" >&2
  fi
else
  echo "== PostgreSQL suites skipped: GEARUQ_TEST_POSTGRES_URL is not set (scripts/postgres.sh prints one)"
fi
# The OpenAPI document against the live service, on the binary `cargo test` built (target/debug/gearuq).
bash scripts/fuzz-openapi.sh
echo "== the Python client against the service"
GEARUQ_BIN="$(pwd)/target/debug/gearuq" bash clients/python/test.sh
GEARUQ_BIN="$(pwd)/target/debug/gearuq" bash tests/e2e/run.sh
bash scripts/aarch64.sh
