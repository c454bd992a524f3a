#!/usr/bin/env bash
# The test command: sets everything up from nothing (.venv, pinned installs), lints, then runs
# the suite (the pure-core tests on two cores, then the `ros` ones). Extra arguments go to one
# pytest run of the whole selection: `bash scripts/test.sh -m "not ros and not slow"` is
# the fast loop (the pure-core tests without the few long convergence runs; `ros` is set by
# test/conftest.py, both markers are registered in pyproject.toml; add `-n 2` for both cores).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
bash scripts/bootstrap.sh
. scripts/env.sh
# pytest rewrites the asserts of every test module it collects: 7-8 s per process each run
# when Python may not write bytecode (some environments set this), a fraction of a second
# from test/__pycache__ (git-ignored) after the first run
unset PYTHONDONTWRITEBYTECODE
# lint and layout (pyproject.toml [tool.ruff]); either fails the test command before any test
# runs (`.venv/bin/ruff format .` applies the layout)
.venv/bin/ruff check --quiet .
.venv/bin/ruff format --check --quiet .
# the core's types (pyproject.toml [tool.mypy]; about 25 s from nothing, seconds when cached)
.venv/bin/mypy
pytest=(.venv/bin/python -m pytest -q -p no:cacheprovider -c pyproject.toml --rootdir "$root" test)
if [ "$#" -gt 0 ]; then
    exec "${pytest[@]}" "$@"
fi
# the whole suite: the pure-core tests on both cores (pytest-xdist), then the `ros` tests one
# at a time (each starts a process graph that needs the machine to itself)
status=0
"${pytest[@]}" -m "not ros" -n 2 || status=$?
"${pytest[@]}" -m ros || status=$?
exit "$status"
