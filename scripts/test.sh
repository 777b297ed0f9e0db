#!/usr/bin/env bash
# Set the workspace up (scripts/setup.sh), then run all tests and build the docs:
#   scripts/test.sh                    # python -m pytest tests
#   scripts/test.sh -k interfaces -x   # extra pytest arguments are passed on
#   scripts/test.sh tests/test_interfaces.py
# Exits non-zero on any failure, including "no tests collected" (pytest's 5).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"

bash scripts/setup.sh
# shellcheck source=env.sh
source scripts/env.sh

# Run the whole tests/ tree unless a path was given.
paths=(tests)
for arg in "$@"; do
    case "$arg" in -*) ;; *) if [ -e "${arg%%::*}" ]; then paths=(); break; fi ;; esac
done

set +e
python -m pytest -ra --strict-markers "${paths[@]}" "$@"
rc=$?
set -e
if [ "$rc" -eq 5 ]; then
    echo "test.sh: pytest collected no tests; treating that as a failure" >&2
    exit 1
fi
# The docs site, warnings as errors (a broken page or docstring reference fails the run too).
if ! python -m sphinx -W -q -b html docs docs/_build/html; then
    echo "test.sh: the docs do not build without warnings (python -m sphinx -W -b html docs docs/_build/html)" >&2
    [ "$rc" -ne 0 ] || rc=1
fi
exit "$rc"
