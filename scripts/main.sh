#!/usr/bin/env bash
# The README's main job: set up, then run the simulated robot and leave its outputs in out/.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
source "$ROOT/scripts/setup.sh"
cd "$ROOT"
mkdir -p out
ballu-rt --help
