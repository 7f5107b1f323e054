#!/usr/bin/env bash
# The Python client's tests against a real `gearuq serve`:
#
#   bash clients/python/test.sh [pytest arguments]
#
# Creates clients/python/.venv when missing, installs the package (editable) with its test extras from PyPI,
# and runs pytest. The tests start the binary GEARUQ_BIN (default: target/debug/gearuq, built by cargo when
# missing and GEARUQ_BIN is unset). Exits non-zero on any failure, and also when pytest collected no test
# (its exit 5). PYTHON picks the interpreter that makes the venv (default python3; 3.9 or newer).
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
root="$(cd "$here/../.." && pwd)"
venv="$here/.venv"

if [ -z "${GEARUQ_BIN:-}" ]; then
  echo "python client: cargo build --bin gearuq"
  (cd "$root" && cargo build --quiet --locked --bin gearuq)
  export GEARUQ_BIN="$root/target/debug/gearuq"
fi

if [ ! -x "$venv/bin/python" ]; then
  echo "python client: creating $venv"
  "${PYTHON:-python3}" -m venv "$venv"
fi
echo "python client: pip install -e '.[test]'"
"$venv/bin/python" -m pip install --quiet --disable-pip-version-check -e "$here[test]"

cd "$here"
status=0
"$venv/bin/python" -m pytest "$@" || status=$?
if [ "$status" -eq 5 ]; then
  echo "python client: pytest collected no test" >&2
fi
exit "$status"
