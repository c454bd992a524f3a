#!/usr/bin/env bash
# Regenerates docs/figures/*.png and docs/figures/README_table.md (the README's figures and
# metrics table): offline runs of the paper scenario under adaptive_hinf, slotine_li and pd,
# analysed by analyze_bag's code, plus the gamma sweep. About 20 s. Extra arguments go to
# scripts/make_figures.py (e.g. --keep-bags DIR).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
py="${PYTHON:-}"
if [ -z "$py" ]; then
  if [ -x .venv/bin/python ]; then py=.venv/bin/python; else py=python3; fi
fi
export MPLBACKEND=Agg
PYTHONPATH="$root${PYTHONPATH:+:$PYTHONPATH}" exec "$py" scripts/make_figures.py "$@"
