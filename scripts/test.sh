#!/usr/bin/env bash
# Sets up everything the tests need, then lints and runs the whole suite (extra arguments go to pytest).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh --with-browser --with-postgres --with-proxy --with-client
.venv/bin/ruff check .
.venv/bin/lint-imports          # layer contracts ([tool.importlinter] in pyproject.toml)
.venv/bin/mypy                  # types of the pure layers ([tool.mypy])
node_modules/.bin/tsc -p tsconfig.json   # JSDoc types of the browser client (static/js)
# the 30 slowest tests are listed at the end (where the suite's time goes); two workers: the suite is mostly waiting on servers, browsers and databases (SARTRUST_TEST_WORKERS=0 runs it serially)
.venv/bin/python -m pytest -n "${SARTRUST_TEST_WORKERS:-2}" --durations=30 "$@"
