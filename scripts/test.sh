#!/usr/bin/env bash
# The test command: sets everything up from nothing (.venv, pinned installs), lints, then runs
# the suite. Extra arguments go to pytest: `bash scripts/test.sh -m "not ros and not slow"` is
# the fast loop (the pure-core tests without the few long convergence runs; `ros` is set by
# test/conftest.py, both markers are registered in pyproject.toml; add `-n 2` for both cores).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
bash scripts/bootstrap.sh
. scripts/env.sh
# lint and layout (pyproject.toml [tool.ruff]); either fails the test command before any test
# runs (`.venv/bin/ruff format .` applies the layout)
.venv/bin/ruff check --quiet .
.venv/bin/ruff format --check --quiet .
# the core's types (pyproject.toml [tool.mypy]; about 25 s from nothing, seconds when cached)
.venv/bin/mypy
exec .venv/bin/python -m pytest -q -p no:cacheprovider -c pyproject.toml --rootdir "$root" test "$@"
