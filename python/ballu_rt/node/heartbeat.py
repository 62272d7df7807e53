"""The heartbeat channel of a node: proof of life, loop timing, and the lockstep acknowledgement.

The supervisor adds one ``latest`` channel per supervised node to the bus (one writer per channel, so each
node has its own). A node rewrites it every loop; the supervisor reads it for ``ballu-rt status``, readiness
and the watchdog, and the simulator bridge reads ``sim_time_ns`` of its lockstep partners: a partner that has
published ``sim_time_ns >= t`` has finished everything it does for the clock tick ``t``.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

PREFIX = "node_"
REMOTE_PREFIX = "robot_node_"  # a robot node's heartbeat on a workstation (the sync link mirrors it)

# Node states published in the `state` field.
SETUP, RUNNING, STOPPING = 0, 1, 2

RECORD = "heartbeat"
"""The record type of the heartbeat channels; its fields are in the channel table (config/channels.yaml)."""


def heartbeat_channel(node_name: str) -> str:
    """The bus channel that carries ``node_name``'s heartbeat."""
    return f"{PREFIX}{node_name}"


def remote_heartbeat_channel(node_name: str) -> str:
    """Where a workstation keeps the heartbeat of the robot's node ``node_name`` (mirrored by the sync link:
    a launch file's ``sync.heartbeats``)."""
    return f"{REMOTE_PREFIX}{node_name}"


def with_remote_heartbeats(table: Any, node_names: Iterable[str]) -> Any:
    """``table`` plus a ``robot_node_<name>`` heartbeat channel per robot node mirrored to this host."""
    names = list(node_names)
    if not names:
        return table
    return table.with_channels({remote_heartbeat_channel(n): heartbeat_channel_spec() for n in names},
                               source=f"{table.source} + the robot's heartbeats")


def heartbeat_channel_spec() -> dict[str, Any]:
    """The channel-table entry of a heartbeat channel: a latest channel of the ``heartbeat`` record."""
    return {"kind": "latest", "record": RECORD}


def with_heartbeats(table: Any, node_names: Iterable[str]) -> Any:
    """``table`` (a ``ChannelTable`` with the ``heartbeat`` record) plus one heartbeat channel per node."""
    names = list(node_names)
    if names and RECORD not in table.records():
        from ballu_rt.errors import ConfigError

        raise ConfigError(f"the channel table has no record type '{RECORD}', which the heartbeat channels of "
                          f"the nodes use (add it under 'records', as config/channels.yaml does)",
                          path=table.source, key="records")
    return table.with_channels({heartbeat_channel(n): heartbeat_channel_spec() for n in names},
                               source=f"{table.source} + heartbeats")


def record_fields() -> dict[str, str]:
    """The heartbeat record's fields as the project's channel table defines them (for tables built in code,
    e.g. by tests and benchmarks, that need heartbeat channels)."""
    from ballu_rt.bus import ChannelTable
    from ballu_rt.config.paths import channels_file

    return ChannelTable.load(channels_file()).to_dict()["records"][RECORD]
