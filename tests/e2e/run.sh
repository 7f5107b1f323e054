#!/usr/bin/env bash
# End-to-end test of the dashboard: a real `gearuq serve` driven by headless Chromium through playwright-core.
#
#   bash tests/e2e/run.sh
#
# Installs what is missing (Debian's chromium, the npm packages of tests/e2e), builds the binary with cargo
# (a no-op when it is current), starts the service on a free port with a fresh SQLite database, runs the test
# (node's test runner), stops the service. Exits non-zero on any failure. Screenshots land in test-artifacts/.
#
# Environment: GEARUQ_BIN (use this binary, skip cargo), CHROMIUM (default /usr/bin/chromium),
# GEARUQ_E2E_ARTIFACTS (default test-artifacts/), GEARUQ_E2E_KEEP=1 (keep the temp dir with the server log),
# GEARUQ_CHECK_DIST=1 (first fail if the committed web/dist is not what web/src builds to; needs npm ci in web/).
# A second service runs with --auth token for auth.test.mjs (token field, 401/403 messages, the event stream
# with the token in a header), and its log is checked for the tokens' secrets afterwards.
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
root="$(cd "$here/../.." && pwd)"
export GEARUQ_E2E_ARTIFACTS="${GEARUQ_E2E_ARTIFACTS:-$root/test-artifacts}"
mkdir -p "$GEARUQ_E2E_ARTIFACTS"

chromium="${CHROMIUM:-/usr/bin/chromium}"
if [ ! -x "$chromium" ]; then
  echo "e2e: installing chromium (Debian package)"
  if [ "$(id -u)" -eq 0 ]; then sudo=""; else sudo="sudo"; fi
  $sudo apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq chromium >/dev/null
fi
export CHROMIUM="$chromium"

command -v node >/dev/null || { echo "e2e: node is missing (apt-get install nodejs npm)" >&2; exit 1; }
if [ ! -f "$here/node_modules/playwright-core/package.json" ]; then
  echo "e2e: npm ci in tests/e2e"
  (cd "$here" && npm ci --no-audit --no-fund --loglevel=error)
fi

if [ -n "${GEARUQ_CHECK_DIST:-}" ]; then
  echo "e2e: checking that web/dist is built from web/src"
  (cd "$root/web" && { [ -d node_modules/esbuild ] || npm ci --no-audit --no-fund --loglevel=error; } && node build.mjs --check)
fi

if [ -n "${GEARUQ_BIN:-}" ]; then
  bin="$GEARUQ_BIN"
else
  echo "e2e: cargo build --bin gearuq"
  (cd "$root" && cargo build --quiet --bin gearuq)
  bin="$root/target/debug/gearuq"
fi

tmp="$(mktemp -d "${TMPDIR:-/tmp}/gearuq-e2e.XXXXXX")"
port="$(node -e 'const s=require("net").createServer().listen(0,"127.0.0.1",()=>{console.log(s.address().port);s.close()})')"
url="http://127.0.0.1:$port"
server=""
auth_server=""
cleanup() {
  status=$?
  if [ -n "$auth_server" ]; then kill "$auth_server" 2>/dev/null || true; fi
  if [ -n "$server" ] && kill -0 "$server" 2>/dev/null; then
    kill "$server" 2>/dev/null || true
    for _ in $(seq 50); do kill -0 "$server" 2>/dev/null || break; sleep 0.1; done
    kill -9 "$server" 2>/dev/null || true
  fi
  if [ "$status" -ne 0 ] && [ -f "$tmp/server.log" ]; then
    echo "e2e: last lines of the server log:" >&2
    tail -n 40 "$tmp/server.log" >&2 || true
    [ -f "$tmp/auth-server.log" ] && tail -n 20 "$tmp/auth-server.log" >&2 || true
  fi
  if [ -z "${GEARUQ_E2E_KEEP:-}" ]; then rm -rf "$tmp"; else echo "e2e: kept $tmp"; fi
  exit "$status"
}
trap cleanup EXIT

echo "e2e: starting $bin serve on $url"
"$bin" serve --addr "127.0.0.1:$port" --database-url "sqlite://$tmp/e2e.db" --workers 2 >"$tmp/server.log" 2>&1 &
server=$!
for i in $(seq 300); do
  if ! kill -0 "$server" 2>/dev/null; then
    echo "e2e: the server exited before answering" >&2
    exit 1
  fi
  if node -e 'fetch(process.argv[1]).then(r=>process.exit(r.ok?0:1),()=>process.exit(1))' "$url/healthz"; then break; fi
  if [ "$i" -eq 300 ]; then echo "e2e: no answer from $url/healthz after 60 s" >&2; exit 1; fi
  sleep 0.2
done

# A second service with --auth token, and a submitter and a reader token for it (the secret is the last line).
auth_port="$(node -e 'const s=require("net").createServer().listen(0,"127.0.0.1",()=>{console.log(s.address().port);s.close()})')"
auth_url="http://127.0.0.1:$auth_port"
auth_db="sqlite://$tmp/auth.db"
submitter_token="$("$bin" token create --name e2e --role submitter --database-url "$auth_db" | tail -n 1)"
reader_token="$("$bin" token create --name e2e --role reader --database-url "$auth_db" | tail -n 1)"
"$bin" serve --auth token --addr "127.0.0.1:$auth_port" --database-url "$auth_db" --workers 1 >"$tmp/auth-server.log" 2>&1 &
auth_server=$!
for i in $(seq 300); do
  if node -e 'fetch(process.argv[1]).then(r=>process.exit(r.ok?0:1),()=>process.exit(1))' "$auth_url/healthz"; then break; fi
  if [ "$i" -eq 300 ]; then echo "e2e: no answer from $auth_url/healthz after 60 s" >&2; exit 1; fi
  sleep 0.2
done

echo "e2e: running the browser tests"
cd "$here"
GEARUQ_E2E_URL="$url" node --test --test-concurrency=1 --test-reporter=spec dashboard.test.mjs analysis.test.mjs
GEARUQ_E2E_AUTH_URL="$auth_url" GEARUQ_E2E_SUBMITTER_TOKEN="$submitter_token" GEARUQ_E2E_READER_TOKEN="$reader_token" \
  node --test --test-reporter=spec auth.test.mjs
if grep -qF -e "$submitter_token" -e "$reader_token" "$tmp/auth-server.log"; then
  echo "e2e: a token secret reached the server log" >&2
  exit 1
fi
echo "e2e: screenshots in $GEARUQ_E2E_ARTIFACTS"
