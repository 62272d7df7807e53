#!/usr/bin/env bash
# Build and run the C++ unit tests three times: plain (-Werror), ASan+UBSan, and TSan.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
jobs="$(nproc)"
run() {  # run NAME SANITIZERS
  local dir="build/ctest-$1"
  cmake -S . -B "$dir" -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo -DBALLU_BUILD_TESTS=ON -DBALLU_WERROR=ON \
    -DBALLU_SANITIZE="$2" >/dev/null
  cmake --build "$dir" -j "$jobs"
  ctest --test-dir "$dir/cpp" --output-on-failure -j "$jobs"  # tests live in cpp/ (enable_testing there)
}
run release ""
run asan "address;undefined"
run tsan "thread"
