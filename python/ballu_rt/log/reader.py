"""Reading ballu-rt MCAP logs back into numpy: one structured array per channel, across rotated files.

Reading is a linear pass over the records, so a file cut short by a SIGKILL (no summary, maybe half a chunk at
the end) yields every complete chunk and is reported as truncated instead of failing.
"""

from __future__ import annotations

import dataclasses
import json
import struct
from collections.abc import Iterable
from pathlib import Path

import numpy as np
from mcap.exceptions import McapError
from mcap.records import Channel, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from ballu_rt.errors import BalluError
from ballu_rt.log.schema import decode_records, dtype_from_json, dtype_from_schema


@dataclasses.dataclass
class ChannelLog:
    """Everything logged on one channel, in log order."""
    name: str
    records: np.ndarray   # structured, dtype from the channel's JSON schema
    t_ns: np.ndarray      # bus write time of each record (CLOCK_MONOTONIC ns)
    seq: np.ndarray       # bus sequence number (low 32 bits)

    def __len__(self) -> int:
        return len(self.records)


@dataclasses.dataclass
class FileInfo:
    path: Path
    complete: bool        # has its footer: closed cleanly
    messages: int
    error: str = ""       # why reading stopped early, for a truncated file


@dataclasses.dataclass
class Log:
    channels: dict[str, ChannelLog]
    files: list[FileInfo]
    metadata: dict[str, str]

    def __getitem__(self, name: str) -> ChannelLog:
        try:
            return self.channels[name]
        except KeyError:
            known = ", ".join(self.channels)
            raise BalluError(f"no channel {name!r} in the log (channels: {known})") from None


def log_files(paths: Iterable[str | Path]) -> list[Path]:
    """Expand folders into their ``*.mcap`` files (sorted: rotation order); keep files as given."""
    out: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir():
            found = sorted(p.glob("*.mcap"))
            if not found:
                raise BalluError(f"{p}: no .mcap files in this folder")
            out.extend(found)
        elif p.is_file():
            out.append(p)
        else:
            raise BalluError(f"{p}: no such file or folder")
    return out


def read_log(paths: Iterable[str | Path] | str | Path, channels: Iterable[str] | None = None) -> Log:
    """Read one or more MCAP files (or folders of them) into one ``Log``."""
    if isinstance(paths, str | Path):
        paths = [paths]
    wanted = set(channels) if channels is not None else None
    raw: dict[str, tuple[np.dtype, list[bytes], list[int], list[int]]] = {}
    files: list[FileInfo] = []
    metadata: dict[str, str] = {}
    for path in log_files(paths):
        schemas: dict[int, Schema] = {}
        chans: dict[int, Channel] = {}
        count, complete, error = 0, False, ""
        with open(path, "rb") as f:
            try:
                for record in StreamReader(f, record_size_limit=1 << 30).records:
                    if isinstance(record, Schema):
                        schemas[record.id] = record
                    elif isinstance(record, Channel):
                        chans[record.id] = record
                    elif isinstance(record, Message):
                        ch = chans[record.channel_id]
                        if wanted is not None and ch.topic not in wanted:
                            continue
                        if ch.topic not in raw:
                            exact = ch.metadata.get("numpy_dtype")
                            dtype = (dtype_from_json(exact) if exact else
                                     dtype_from_schema(json.loads(schemas[ch.schema_id].data)))
                            raw[ch.topic] = (dtype, [], [], [])
                        entry = raw[ch.topic]
                        entry[1].append(record.data)
                        entry[2].append(record.log_time)
                        entry[3].append(record.sequence)
                        count += 1
                    elif isinstance(record, Metadata) and record.name == "ballu-rt" and not metadata:
                        metadata = dict(record.metadata)
                    elif isinstance(record, Footer):
                        complete = True
            except (McapError, struct.error, EOFError, ValueError, KeyError) as err:
                error = f"{type(err).__name__}: {err}" if str(err) else type(err).__name__
        files.append(FileInfo(path, complete, count, error))
    out = {}
    for name, (dtype, data, t, seq) in raw.items():
        out[name] = ChannelLog(name, decode_records(data, dtype), np.asarray(t, dtype=np.int64),
                               np.asarray(seq, dtype=np.int64))
    return Log(out, files, metadata)
