"""The bus from Python: a thin layer over the C++ core that speaks numpy structured records.

    table = ChannelTable.load("config/channels.yaml")
    bus = Bus.create("sim", table)            # or Bus.attach("sim", table)
    with bus.writer("imu") as w:
        w.write({"t_ns": 1, "accel_m_per_s2": [0, 0, 9.81], "gyro_rad_per_s": [0, 0, 0]})
    batch = bus.reader("imu", start="oldest").read_new()
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from functools import partial
from typing import Any, Literal

import numpy as np

from ballu_rt._core import bus as _core
from ballu_rt.bus.errors import InvalidInput
from ballu_rt.bus.table import ChannelTable

DEFAULT_SEGMENT_MODE: int = _core.DEFAULT_SEGMENT_MODE  # the C++ core's (segment.hpp), 0660


@dataclass(slots=True)
class Sample:
    """One record of a latest channel: its fields, its sequence number and its publish time."""

    record: np.void
    seq: int
    t_ns: int  # CLOCK_MONOTONIC at publish

    def __getitem__(self, field: str) -> Any:
        """``sample["t_ns"]`` is ``sample.record["t_ns"]``."""
        return self.record[field]


@dataclass(slots=True)
class Batch:
    """New records of a stream channel, in order; ``lost`` records were overwritten before they were read."""

    records: np.ndarray
    seqs: np.ndarray
    t_ns: np.ndarray
    lost: int

    def __len__(self) -> int:
        return len(self.records)


def _bad(message: str, channel: str, field: str | None = None) -> InvalidInput:
    err = InvalidInput(message)
    err.channel, err.field = channel, field
    return err


class Bus:
    """A robot namespace's shared-memory segment (``/dev/shm/ballu.<namespace>``)."""

    def __init__(self, core: _core.Bus, namespace: str, table: ChannelTable) -> None:
        self._core = core
        self.namespace = namespace
        self.table = table

    @classmethod
    def create(cls, namespace: str, table: ChannelTable, replace_stale: bool = False,
               mode: int = DEFAULT_SEGMENT_MODE) -> Bus:
        """Create the segment. SegmentExists if one exists, unless it is stale (creator dead) and
        ``replace_stale`` is set."""
        return cls(_core.Bus.create(namespace, table._core, replace_stale, mode), namespace, table)

    @classmethod
    def attach(cls, namespace: str, table: ChannelTable | None = None) -> Bus:
        """Attach to an existing segment. With ``table``, a different schema raises SchemaMismatch naming the
        channel and field; without, the table is read from the segment itself."""
        core = _core.Bus.attach(namespace, table._core if table is not None else None)
        return cls(core, namespace, table if table is not None else ChannelTable(core.table, "<segment>"))

    @staticmethod
    def remove(namespace: str) -> None:
        """Unlink the segment; processes still attached to it get SegmentRemoved on their next call."""
        _core.Bus.remove(namespace)

    def remove_self(self) -> bool:
        """Mark this segment removed and unlink its name, unless the name now belongs to another segment (one
        that replaced it: left to its owner). True when the name was unlinked."""
        return self._core.remove_self()

    @staticmethod
    def probe(namespace: str) -> dict[str, Any]:
        """A segment's state without attaching: exists, complete, creator_pid, creator_alive, ..."""
        return _core.Bus.probe(namespace)

    @staticmethod
    def exists(namespace: str) -> bool:
        return bool(_core.Bus.probe(namespace)["exists"])

    @staticmethod
    def path(namespace: str) -> str:
        return _core.Bus.path(namespace)

    # -- queries -----------------------------------------------------------------------------------------
    def channels(self) -> list[str]:
        return self.table.channels()

    def dtype(self, channel: str) -> np.dtype:
        return self.table.dtype(channel)

    def info(self) -> list[dict[str, Any]]:
        """Per channel: name, kind, capacity, record_size, seq, last_write_ns, writer_pid, writer_alive,
        lost_total (records lost by all readers together), takeovers."""
        return self._core.info()

    def header(self) -> dict[str, Any]:
        return self._core.header()

    @property
    def removed(self) -> bool:
        """True once the segment was removed (a new bus of this namespace would be a different segment)."""
        return self._core.removed

    # -- endpoints ---------------------------------------------------------------------------------------
    def writer(self, channel: str) -> Writer:
        """Claim the channel for this process (WriterBusy if a live other process holds it)."""
        return Writer(self._core, channel, self.table.dtype(channel))

    def reader(self, channel: str, start: Literal["now", "oldest"] = "now") -> LatestReader | StreamReader:
        """A reader: LatestReader for latest channels, StreamReader (own cursor) for streams.

        ``start="now"``: only what is published from now on is new (``read_new``, ``wait``); ``"oldest"``: a
        stream's reader starts at the oldest record the ring still holds, a latest reader counts the record
        there now as new. ``read()`` of a latest channel always returns the newest record.
        """
        info = self.table.channel(channel)
        if start not in ("now", "oldest"):
            raise _bad(f"start must be 'now' or 'oldest', got {start!r}", channel)
        if info.kind == "latest":
            return LatestReader(self._core.latest_reader(channel, start == "oldest"), channel,
                                self.table.dtype(channel))
        return StreamReader(self._core.stream_reader(channel, start == "oldest"), channel, info.capacity,
                            self.table.dtype(channel))

    def __repr__(self) -> str:
        return f"Bus({self.namespace!r}, {len(self.table)} channels)"


class Writer:
    """The one writer of a channel.

    ``write(record) -> seq`` publishes one record: a 0-d (or 1-element) array of the channel's dtype, a numpy
    record of it, or a dict setting every field. ``write_many(records) -> seq`` publishes an array of records
    in order (a stream's readers are woken once). An array of exactly ``dtype`` goes straight from its bytes
    into shared memory in one C++ call; anything else is checked and converted first (errors name the field).
    ``write_at(records, first_seq, t_ns) -> head`` is the mirror write of the sync daemon: the records keep
    another bus's sequence numbers (first_seq, first_seq + 1, ...) and publish times (``t_ns``, one per
    record); numbers already here are dropped, numbers skipped are lost records for this bus's readers.
    """

    __slots__ = ("_core", "channel", "dtype", "write", "write_at", "write_many")

    def __init__(self, core_bus: _core.Bus, channel: str, dtype: np.dtype) -> None:
        self.channel, self.dtype = channel, dtype
        # The converters are plain functions (no reference back to self: no cycle, so dropping the Writer
        # releases the claim at once).
        self._core = core_bus.writer(channel, dtype, partial(_as_records, channel, dtype, True),
                                     partial(_as_records, channel, dtype, False))
        self.write = self._core.write
        self.write_many = self._core.write_many
        self.write_at = self._core.write_at

    def new_record(self) -> np.ndarray:
        """A zeroed record (0-d array) to fill in and write."""
        return np.zeros((), self.dtype)

    def close(self) -> None:
        """Release the writer claim (another process may then write)."""
        self._core.close()

    @property
    def previous_pid(self) -> int:
        """Non-zero when this writer took over the claim of a dead writer (that process's pid)."""
        return self._core.previous_pid

    def __enter__(self) -> Writer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _as_records(channel: str, dtype: np.dtype, single: bool, value: Any) -> np.ndarray:
    """Anything a writer accepts -> a contiguous array of ``dtype`` (the slow path of write / write_many)."""
    if isinstance(value, Mapping):
        if not single:
            raise _bad("write_many takes an array of records, not a dict", channel)
        return _from_dict(channel, dtype, value)
    if isinstance(value, np.void | np.ndarray) and value.dtype.names is not None:
        _check_dtype(channel, dtype, value.dtype)
        arr = np.ascontiguousarray(value, dtype=dtype)
        if single and arr.size != 1:
            raise _bad(f"channel {channel!r}: write takes one record, got an array of shape "
                       f"{arr.shape} (use write_many)", channel)
        return arr
    raise _bad(f"channel {channel!r}: expected a record of dtype {dtype} or a dict of fields, "
               f"got {type(value).__name__}", channel)


def _check_dtype(channel: str, want_dtype: np.dtype, dtype: np.dtype) -> None:
    if dtype == want_dtype:
        return
    want = want_dtype.fields
    have = dtype.fields or {}
    for name, (ftype, offset, *_rest) in want.items():
        if name not in have:
            raise _bad(f"channel {channel!r}: the record has no field {name!r}", channel, name)
        htype, hoffset, *_ = have[name]
        if htype != ftype or hoffset != offset:
            raise _bad(f"channel {channel!r} field {name!r}: the record has {htype} at offset "
                       f"{hoffset}, the channel {ftype} at offset {offset}", channel, name)
    extra = [n for n in have if n not in want]
    if extra:
        raise _bad(f"channel {channel!r}: the record has an unknown field {extra[0]!r}", channel, extra[0])
    raise _bad(f"channel {channel!r}: the record's layout differs (itemsize {dtype.itemsize}, the "
               f"channel's {want_dtype.itemsize})", channel)


def _from_dict(channel: str, dtype: np.dtype, values: Mapping[str, Any]) -> np.ndarray:
    """A dict of fields -> a record; every value is stored exactly or refused (InvalidInput naming channel and
    field), never silently changed: bools only in bool fields; integers in integer fields within range, and
    in float fields only if the float holds them exactly; floats in float fields, rounded to the field's
    precision but refused where they overflow it (1e300 in a float32 would be inf). NaN and ±inf given
    explicitly are kept: a sensor may report them."""
    rec = np.zeros((), dtype)
    fields = dtype.fields
    for name in values:
        if name not in fields:
            raise _bad(f"channel {channel!r}: unknown field {name!r} (fields: {', '.join(fields)})",
                       channel, name)
    for name, (ftype, *_rest) in fields.items():
        if name not in values:
            raise _bad(f"channel {channel!r}: field {name!r} is missing (a record sets every field)",
                       channel, name)
        shape, base = ftype.shape, ftype.base
        try:
            value = np.asarray(values[name])
        except (TypeError, ValueError) as err:
            raise _bad(f"channel {channel!r} field {name!r}: {err}", channel, name) from None
        if value.shape != shape:
            raise _bad(f"channel {channel!r} field {name!r}: expected shape {shape}, got {value.shape}",
                       channel, name)
        kind = value.dtype.kind
        if kind == "b" and base.kind != "b":
            raise _bad(f"channel {channel!r} field {name!r}: a bool where a {base} number belongs (write 0 "
                       "or 1 if a number is meant)", channel, name)
        if not np.can_cast(value.dtype, base, casting="same_kind") and not (
                kind in "iu" and base.kind in "iu"):
            raise _bad(f"channel {channel!r} field {name!r}: cannot store {value.dtype} values in a "
                       f"{base} field", channel, name)
        if base.kind in "iu" and value.size and kind in "iu":
            info = np.iinfo(base)
            if value.min() < info.min or value.max() > info.max:
                raise _bad(f"channel {channel!r} field {name!r}: value out of range for {base}",
                           channel, name)
        if base.kind == "f" and kind in "iuf" and value.dtype != base:
            with np.errstate(over="ignore", invalid="ignore"):
                stored = value.astype(base)
            if kind == "f":
                over = np.isfinite(value) & ~np.isfinite(stored)
                if over.any():
                    first = value[over].flat[0]
                    raise _bad(f"channel {channel!r} field {name!r}: {first!s} overflows {base} (largest "
                               f"{np.finfo(base).max:.4g}; NaN and ±inf are stored when given)",
                               channel, name)
            elif value.size:
                exact = 2 ** (np.finfo(base).nmant + 1)  # every integer up to this is a float of the field
                if value.min() < -exact or value.max() > exact:
                    for v, f in zip(value.flat, stored.flat, strict=True):
                        if int(f) != int(v):
                            raise _bad(f"channel {channel!r} field {name!r}: the integer {int(v)} is not "
                                       f"exactly a {base} (beyond ±2**{np.finfo(base).nmant + 1} a float "
                                       "skips integers)", channel, name)
            value = stored
        rec[name] = value
    return rec


def _check_wait(channel: str, timeout_s: float | None, spin_s: float) -> None:
    """Timeouts: any non-negative number of seconds, None or inf for ever; NaN and negatives are mistakes."""
    for name, value in (("timeout_s", timeout_s), ("spin_s", spin_s)):
        if value is None and name == "timeout_s":
            continue
        if isinstance(value, bool) or not isinstance(value, int | float) or math.isnan(value) or value < 0:
            forever = " (None or math.inf: for ever)" if name == "timeout_s" else ""
            raise _bad(f"channel {channel!r}: {name} must be a non-negative number of seconds{forever}, got "
                       f"{value!r}", channel)


class LatestReader:
    """Reads a latest channel: the newest whole record, or waits for a newer one.

    The allocation-free calls, straight into C++ (for tight loops):
    ``read_into(out) -> seq`` copies the newest record into ``out`` (a 0-d array of ``dtype``; 0: never
    written); ``wait_into(out, timeout_s, spin_s=0.0) -> seq`` waits like ``wait`` (0 on timeout).
    """

    __slots__ = ("_core", "channel", "dtype", "read_into", "wait_into")
    kind = "latest"

    def __init__(self, core: _core.LatestReader, channel: str, dtype: np.dtype) -> None:
        self._core, self.channel, self.dtype = core, channel, dtype
        self.read_into = core.read_into
        self.wait_into = core.wait_into

    def read(self) -> Sample | None:
        """The newest record (even if already seen); None if the channel was never written. Never blocks."""
        got = self._core.read(self.dtype)
        return None if got is None else Sample(*got)

    def read_new(self) -> Sample | None:
        """The newest record if it is newer than the last one this reader returned, else None."""
        got = self._core.read_new(self.dtype)
        return None if got is None else Sample(*got)

    @property
    def has_new(self) -> bool:
        """True when a record newer than the last one returned is there."""
        return self._core.has_new

    def wait(self, timeout_s: float | None = None, spin_s: float = 0.0) -> Sample | None:
        """Block (GIL released) until a record newer than the last one returned is published; None on timeout.
        ``timeout_s``: any non-negative number of seconds; None or ``math.inf`` waits for ever (Ctrl-C still
        interrupts); NaN and negatives are InvalidInput. ``spin_s`` > 0 busy-polls that long before sleeping:
        the lowest latency, at the cost of a busy core."""
        _check_wait(self.channel, timeout_s, spin_s)
        if not self._core.has_new and not self._core.wait(timeout_s, spin_s):
            return None
        return self.read()


    @property
    def last_seq(self) -> int:
        """Sequence number of the last record returned (0: none yet)."""
        return self._core.last_seq


class StreamReader:
    """Reads a stream channel with its own cursor: every record in order, or an exact count of lost ones."""

    __slots__ = ("_core", "capacity", "channel", "dtype")
    kind = "stream"

    def __init__(self, core: _core.StreamReader, channel: str, capacity: int, dtype: np.dtype) -> None:
        self._core, self.channel, self.capacity, self.dtype = core, channel, capacity, dtype

    def read_new(self, max_records: int | None = None) -> Batch:
        """All records published since the last call (at most ``max_records``); may be empty."""
        limit = self.capacity if max_records is None else max(0, int(max_records))
        records, seqs, t_ns, lost = self._core.read(self.dtype, limit)
        return Batch(records, seqs, t_ns, lost)

    def wait(self, timeout_s: float | None = None, max_records: int | None = None,
             spin_s: float = 0.0) -> Batch | None:
        """Block (GIL released) until at least one new record, then read them; None on timeout. ``timeout_s``
        and ``spin_s`` as for ``LatestReader.wait``."""
        _check_wait(self.channel, timeout_s, spin_s)
        if not self._core.available and not self._core.wait(timeout_s, spin_s):
            return None
        return self.read_new(max_records)

    @property
    def lost(self) -> int:
        """Records this reader lost in total."""
        return self._core.lost

    @property
    def available(self) -> int:
        return self._core.available

    @property
    def next_seq(self) -> int:
        return self._core.next_seq
