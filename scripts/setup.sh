#!/usr/bin/env bash
# Set up a development/CI environment from the project's own files: system packages, a venv in .venv with the
# CPU build of torch, and ballu-rt installed editable with every extra: the stacks (all), the benchmarks'
# peers (bench) and the test and lint tools (dev). Safe to run again; fast when up to date.
# Sourced by scripts/main.sh and scripts/test.sh; leaves the venv activated.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"

# System packages: compiler, EGL/Mesa for headless MuJoCo rendering, systemd-analyze for the unit check,
# libsodium for the sync link, iproute2 for the two-host test (network namespaces).
APT_PACKAGES=(g++ python3-venv python3-dev libegl1 libegl-mesa0 libgl1-mesa-dri libgles2 systemd libsodium-dev iproute2)
missing=()
for pkg in "${APT_PACKAGES[@]}"; do
  dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" || missing+=("$pkg")
done
if [ ${#missing[@]} -gt 0 ]; then
  if [ "$(id -u)" = 0 ]; then
    echo "setup: installing system packages: ${missing[*]}"
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
  else
    echo "setup: warning: missing system packages (run as root to install): ${missing[*]}" >&2
  fi
fi

PY="${PYTHON:-python3}"
if [ ! -x .venv/bin/python ]; then
  echo "setup: creating .venv"
  "$PY" -m venv .venv
fi
# shellcheck disable=SC1091
source .venv/bin/activate
export PIP_DISABLE_PIP_VERSION_CHECK=1
# Headless MuJoCo rendering (CPU, Mesa llvmpipe), chosen before any process imports mujoco.
export MUJOCO_GL="${MUJOCO_GL:-egl}"
# pip warns about every package missing from this machine's local indexes; keep real errors only.
pipq() { pip install -q "$@" 2> >(grep -v "is ignored: it is neither a file nor a directory" >&2); }

# torch: the CPU build first, so that no dependency pulls a multi-GB CUDA build.
if ! python -c "import torch" 2>/dev/null; then
  echo "setup: installing torch (CPU build)"
  pipq "torch==2.13.0"
fi

# The build tools, then the project itself (editable: Python edits are live, C++ is rebuilt on reinstall).
stamp=.venv/.ballu-setup-stamp
want="$(cat pyproject.toml CMakeLists.txt $(find cpp -name 'CMakeLists.txt' -o -name '*.cpp' -o -name '*.hpp' | sort) 2>/dev/null | sha256sum | cut -d' ' -f1)"
if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ] || ! python -c "import ballu_rt._core" 2>/dev/null; then
  echo "setup: installing ballu-rt[all,bench,dev] (builds the C++ core)"
  pipq "scikit-build-core>=0.10" "pybind11>=2.13" cmake ninja
  pipq --no-build-isolation -e ".[all,bench,dev]"
  echo "$want" > "$stamp"
fi
