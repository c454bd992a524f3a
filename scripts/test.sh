#!/usr/bin/env bash
# The test command: sets everything up from nothing (.venv, pinned installs), then runs the suite.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
bash scripts/bootstrap.sh
. scripts/env.sh
exec .venv/bin/python -m pytest -q -p no:cacheprovider test "$@"
