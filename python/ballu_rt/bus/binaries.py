"""The bus's C++ programs (ballu_bus_stress, ballu_bench_bus), installed next to the extension module."""

from __future__ import annotations

import os
from pathlib import Path

from ballu_rt.bus.errors import BusError


def binary(name: str) -> Path:
    """Path of an installed C++ program of the bus; BusError if the build did not install it."""
    import ballu_rt._core as core

    path = Path(core.__file__).resolve().parent / "bin" / name
    if not (path.is_file() and os.access(path, os.X_OK)):
        raise BusError(f"{name} is not installed at {path}: rebuild with "
                       "`pip install --no-build-isolation -e .`")
    return path
