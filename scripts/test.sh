#!/usr/bin/env bash
# The README's test command: set up, then lint, C++ unit tests (plain and sanitizer builds) and the pytest suite.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
source "$ROOT/scripts/setup.sh"
cd "$ROOT"

echo "== ruff"
ruff check python tests benchmarks

echo "== C++ unit tests (ctest: release, ASan+UBSan, TSan)"
bash scripts/cpp-tests.sh

echo "== pytest"
python -m pytest "$@"
