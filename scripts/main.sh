#!/usr/bin/env bash
# The README's main job: set up, then run the simulated robot and leave its outputs in out/.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
source "$ROOT/scripts/setup.sh"
cd "$ROOT"
mkdir -p out
# The simulated robot (config/sim.yaml): 30 simulated seconds in lockstep; log, plots and process logs land in
# out/sim/<timestamp>/ (out/sim/latest).
ballu-rt up config/sim.yaml --duration 30
ballu-rt log info out/sim/latest/log
