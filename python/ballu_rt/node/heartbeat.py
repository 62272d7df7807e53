"""The heartbeat channel of a node: proof of life, loop timing, and the lockstep acknowledgement.

The supervisor adds one ``latest`` channel per supervised node to the bus (one writer per channel, so each
node has its own). A node rewrites it every loop; the supervisor reads it for ``ballu-rt status``, readiness
and the watchdog, and the simulator bridge reads ``sim_time_ns`` of its lockstep partners: a partner that has
published ``sim_time_ns >= t`` has finished everything it does for the clock tick ``t``.
"""

from __future__ import annotations

from typing import Any

PREFIX = "node_"

# Node states published in the `state` field.
SETUP, RUNNING, STOPPING = 0, 1, 2
STATE_NAMES = {SETUP: "setup", RUNNING: "running", STOPPING: "stopping"}

FIELDS: dict[str, str] = {
    "pid": "int64",
    "state": "int64",            # SETUP / RUNNING / STOPPING
    "loops": "int64",            # steps done so far
    "sim_time_ns": "int64",      # last clock tick fully handled (-1 before the first / on wall time)
    "target_rate_hz": "float64",  # 0 for an event loop
    "rate_hz": "float64",        # measured steps per wall second, over the last window
    "jitter_p50_us": "float64",  # |actual - ideal start time| of a step, in the node's clock
    "jitter_p99_us": "float64",
    "step_p99_us": "float64",    # wall time spent inside step()
    "overruns": "int64",         # steps that ended after the next one was due
}


def heartbeat_channel(node_name: str) -> str:
    """The bus channel that carries ``node_name``'s heartbeat."""
    return f"{PREFIX}{node_name}"


def heartbeat_channel_spec() -> dict[str, Any]:
    """The channel-table entry of a heartbeat channel (as in config/channels.yaml)."""
    return {"kind": "latest", "fields": dict(FIELDS)}
