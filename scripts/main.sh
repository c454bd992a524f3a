#!/usr/bin/env bash
# The main job: sets everything up from nothing, runs the paper's rigid scenario end to end over
# a real ROS graph (recorder, controller and sim as separate processes), prints the results and
# writes the bag under bags/ and the paper's figures next to it.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
bash scripts/bootstrap.sh
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-$(( ($$ % 90) + 5 ))}"
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export MPLBACKEND=Agg
out="bags/paper_rigid_$(date -u +%Y%m%dT%H%M%SZ)"
.venv/bin/run_experiment config/paper_rigid.yaml --output "$out" "$@"
if .venv/bin/python -c "import robot_hinf_control.figures" 2>/dev/null; then
  .venv/bin/analyze_bag "$out" --plots "$out/figures" > /dev/null && echo "figures: $out/figures"
fi
