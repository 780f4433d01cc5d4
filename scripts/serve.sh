#!/usr/bin/env bash
# Sets up the package and starts the study server on the embedded default (SQLite file in the
# working directory, default protocol). Extra arguments go to `sartrust serve`.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
exec .venv/bin/sartrust serve "$@"
