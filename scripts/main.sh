#!/usr/bin/env bash
# The main job: sets everything up from nothing, runs the paper's rigid scenario end to end over
# a real ROS graph (recorder, controller and sim as separate processes), prints the results and
# writes the bag under bags/ and the paper's figures next to it.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
bash scripts/bootstrap.sh
. scripts/env.sh
out="bags/paper_rigid_$(date -u +%Y%m%dT%H%M%SZ)"
.venv/bin/run_experiment config/paper_rigid.yaml --output "$out" "$@"
.venv/bin/analyze_bag "$out" --plots "$out/figures" > /dev/null
echo "figures: $out/figures"
