"""The sync daemon's ``link`` record as plain values: what ``ballu-rt status``, ``bus list`` and the robot's
agent show of a namespace's link."""

from __future__ import annotations

from typing import Any


def link_status(namespace: str) -> dict[str, Any] | None:
    """The sync daemon's newest ``link`` record on the namespace's bus (None: no link channel, or never
    written), as plain values; ``age_s`` is how old the record itself is."""
    import time

    from ballu_rt.bus import Bus
    from ballu_rt.bus.errors import BusError
    from ballu_rt.bus.text import decode_text

    try:
        bus = Bus.attach(namespace)
        if "link" not in bus.channels():
            return None
        sample = bus.reader("link").read()
    except (BusError, OSError):
        return None
    if sample is None:
        return None
    r = sample.record
    out: dict[str, Any] = {name: (decode_text(r[name]) if name == "last_error" else r[name].item())
                           for name in r.dtype.names}
    out["age_s"] = (time.monotonic_ns() - sample.t_ns) * 1e-9
    return out


def remote_heartbeats(namespace: str) -> list[dict[str, Any]]:
    """The robot's node heartbeats mirrored onto this namespace's bus (``robot_node_<name>``, a launch file's
    ``sync.heartbeats``): name, pid, state, measured rate and the age of the newest, in this host's clock."""
    import time

    from ballu_rt.bus import Bus
    from ballu_rt.bus.errors import BusError
    from ballu_rt.node.heartbeat import REMOTE_PREFIX

    try:
        bus = Bus.attach(namespace)
        names = [c for c in bus.channels() if c.startswith(REMOTE_PREFIX)]
        samples = [(c, bus.reader(c).read()) for c in names]
    except (BusError, OSError):
        return []
    now = time.monotonic_ns()
    out = []
    for c, sample in samples:
        if sample is None:
            continue
        r = sample.record
        out.append({"name": c.removeprefix(REMOTE_PREFIX), "pid": int(r["pid"]), "state": int(r["state"]),
                    "rate_hz": float(r["rate_hz"]), "target_rate_hz": float(r["target_rate_hz"]),
                    "age_s": (now - sample.t_ns) * 1e-9})
    return out


def format_remote_heartbeats(beats: list[dict[str, Any]]) -> str:
    """One line: ``robot's processes (through the link): sensor_poller 1000 Hz 0.01 s ago, ...``."""
    parts = [f"{b['name']} {b['rate_hz']:.0f} Hz {b['age_s']:.2f} s ago" for b in beats]
    return "robot's processes (through the link): " + ", ".join(parts)
