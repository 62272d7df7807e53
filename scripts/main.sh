#!/usr/bin/env bash
# The README's main job: set up, then run the simulated robot and leave its outputs in out/.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
source "$ROOT/scripts/setup.sh"
cd "$ROOT"
mkdir -p out
# The simulated robot walking with the data-driven controller of chapter 4 (config/sim-data-driven.yaml, the
# model shipped in config/controllers/): 40 simulated seconds in lockstep; log, plots (Fig. 4.6/4.7) and the
# video land in out/sim-data-driven/<timestamp>/ (.../latest). The pattern-generator stack: config/sim.yaml.
ballu-rt up config/sim-data-driven.yaml --duration 40
ballu-rt log info out/sim-data-driven/latest/log
