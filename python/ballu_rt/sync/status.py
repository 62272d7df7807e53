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
