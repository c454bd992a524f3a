#!/usr/bin/env bash
# Creates .venv/ at the repository root from nothing and installs the pinned
# dependencies and this package into it. Idempotent: a second run is quick.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
py="${PYTHON:-python3}"
if [ ! -x .venv/bin/python ]; then
  "$py" -m venv .venv
fi
stamp=.venv/.robot_hinf_control-installed
want="$(cat requirements.txt setup.py setup.cfg | sha256sum | cut -d' ' -f1)"
installed() {  # the stamp matches and the package and its executables are really there
  [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$want" ] || return 1
  for exe in sim_node controller_node bag_recorder run_experiment analyze_bag; do
    [ -x ".venv/bin/$exe" ] || return 1
  done
  .venv/bin/python -c "import robot_hinf_control" 2>/dev/null
}
if ! installed; then
  # pip -q is silent for minutes on a fresh clone: say what is going on, step by step
  echo "bootstrap: installing the pinned dependencies (requirements.txt) into .venv; a fresh clone takes a few minutes" >&2
  .venv/bin/python -m pip install -q --disable-pip-version-check -r requirements.txt 2>&1 \
    | grep -v "^WARNING: Location" || true
  echo "bootstrap: installing robot_hinf_control (editable) and its executables" >&2
  .venv/bin/python -m pip install -q --disable-pip-version-check --no-deps --no-build-isolation -e . 2>&1 \
    | grep -v "^WARNING: Location" || true
  .venv/bin/python -c "import robot_hinf_control, rclpy, mcap_ros2" 
  echo "$want" > "$stamp"
fi
# Compile the numba kernels ahead (cached on disk per source version; about 1 s when cached),
# so that no node start-up and no first experiment pays the compilation.
echo "bootstrap: loading the numba kernels (compiling them takes about a minute when the sources changed)" >&2
.venv/bin/python -m robot_hinf_control.warmup
