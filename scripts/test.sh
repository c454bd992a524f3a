#!/usr/bin/env bash
# The test command: sets everything up from nothing (.venv, pinned installs), then runs the suite.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
bash scripts/bootstrap.sh
# Isolate this run's DDS traffic: its own domain, localhost discovery only.
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-$(( ($$ % 90) + 5 ))}"
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export MPLBACKEND=Agg
exec .venv/bin/python -m pytest -q -p no:cacheprovider test "$@"
