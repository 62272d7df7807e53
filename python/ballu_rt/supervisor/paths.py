"""Where a supervisor keeps its per-namespace runtime files: lock, control socket, list of children.

One folder for the machine, chosen like systemd does: ``$BALLU_RUNTIME_DIR`` (tests), ``$RUNTIME_DIRECTORY``
(systemd's RuntimeDirectory=), ``$XDG_RUNTIME_DIR/ballu-rt`` (a login session), ``/run/ballu-rt`` for root,
else ``/tmp/ballu-rt-<uid>``. The CLI commands find a running supervisor through the same rule.
"""

from __future__ import annotations

import os
from pathlib import Path


def runtime_dir() -> Path:
    for var in ("BALLU_RUNTIME_DIR", "RUNTIME_DIRECTORY"):
        if os.environ.get(var):
            return Path(os.environ[var].split(":")[0])
    if os.environ.get("XDG_RUNTIME_DIR"):
        return Path(os.environ["XDG_RUNTIME_DIR"]) / "ballu-rt"
    if os.geteuid() == 0:
        return Path("/run/ballu-rt")
    return Path(f"/tmp/ballu-rt-{os.geteuid()}")


def lock_path(namespace: str) -> Path:
    return runtime_dir() / f"{namespace}.lock"


def socket_path(namespace: str) -> Path:
    return runtime_dir() / f"{namespace}.sock"


def children_path(namespace: str) -> Path:
    return runtime_dir() / f"{namespace}.children.json"


def bus_segment_path(namespace: str) -> Path:
    """The shared-memory segment of a namespace (the bus names it ``/ballu.<namespace>``)."""
    return Path("/dev/shm") / f"ballu.{namespace}"
