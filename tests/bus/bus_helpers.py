"""Helpers shared by the bus tests (a uniquely named module: conftest modules of other folders collide)."""

from __future__ import annotations

from pathlib import Path

from ballu_rt.bus import ChannelTable

CHANNELS_YAML = Path(__file__).resolve().parents[2] / "config" / "channels.yaml"


def payload_table(words: int = 8, capacity: int = 64) -> ChannelTable:
    """A latest and a stream channel of self-checking uint64 records (see tests/bus/selfcheck.py)."""
    return ChannelTable.from_dict({"channels": {
        "state": {"kind": "latest", "fields": {"seq": "uint64", "w": f"uint64[{words}]"}},
        "imu": {"kind": "stream", "capacity": capacity, "fields": {"seq": "uint64", "w": f"uint64[{words}]"}},
    }})
