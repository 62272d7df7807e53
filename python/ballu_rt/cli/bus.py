"""`ballu-rt bus`: create, inspect, list, echo and measure the shared-memory bus of a robot namespace."""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

from ballu_rt.config.cli_options import add_duration, add_namespace, add_quiet, deprecated_positional
from ballu_rt.config.cli_types import int_at_least, octal_mode, positive_float, positive_int
from ballu_rt.errors import BalluError

#: How each action finds its bus without -n: "all" (list: every bus), "only" (the only bus there is), "give".
WITHOUT_NAMESPACE = {"create": "give", "remove": "give", "list": "all", "inspect": "only", "echo": "only",
                     "hz": "only"}
_DEFAULT_TEXT = {"all": "$BALLU_BUS, else every bus", "only": "$BALLU_BUS, else the only bus there is",
                 "give": "$BALLU_BUS"}


def register(subparsers: argparse._SubParsersAction) -> None:
    bus = subparsers.add_parser("bus", help="the shared-memory bus: create, inspect, list, echo, hz",
                                description=__doc__)
    sub = bus.add_subparsers(dest="bus_command", metavar="ACTION", required=True)

    def command(name: str, help_: str, func: Any, positional_ns: bool = True) -> argparse.ArgumentParser:
        p = sub.add_parser(name, help=help_, description=help_)
        ns = add_namespace(p, _DEFAULT_TEXT[WITHOUT_NAMESPACE[name]])
        if positional_ns:  # the old `ballu-rt bus list NS`
            deprecated_positional(p, ns)
        add_quiet(p)
        p.set_defaults(func=func, without_namespace=WITHOUT_NAMESPACE[name])
        return p

    p = command("create", "create the bus segment of a namespace from a channel table (it stays until "
                          "`ballu-rt bus remove`, or until `ballu-rt up` of that namespace replaces it)",
                _create)
    p.add_argument("--channels", type=Path, default=None,
                   help="channel table YAML (default: $BALLU_CHANNELS, else channels.yaml of the "
                        "configuration folders, see ballu_rt.config.paths)")
    p.add_argument("--replace-stale", action="store_true",
                   help="replace an existing segment nobody is attached to (its creator exited)")
    p.add_argument("--mode", type=octal_mode, default=None,
                   help="permissions, octal (default: the bus's, 0660: owner and group)")

    p = command("inspect", "show a segment's header and channel table with record layouts", _inspect)
    p.add_argument("--json", action="store_true", help="print JSON instead of text")
    p.add_argument("--c-struct", action="store_true", help="print the records as C structs")

    command("remove", "remove (unlink) the bus segment of a namespace", _remove)

    p = command("list", "channels with kind, sequence, age of last write, writer and losses (without a "
                        "namespace: of every bus)", _list)
    p.add_argument("--json", action="store_true", help="print JSON instead of text")

    for name, func, help_ in (("echo", _echo, "print the records of a channel as they are written"),
                              ("hz", _hz, "measure the publish rate of a channel")):
        p = command(name, help_, func, positional_ns=False)
        p.add_argument("channel", help="channel name")
        p.add_argument("--count", type=positive_int, default=None, help="stop after N records")
        add_duration(p, None, "stop after this much wall time", default_text="default: no time limit", old=())
        if name == "echo":
            p.add_argument("--start", choices=("now", "oldest"), default="now",
                           help="streams: from new records (default) or the oldest still in the ring")
            p.add_argument("--fields", default=None, help="comma-separated fields to print (default: all)")
            p.add_argument("--no-wait", action="store_true",
                           help="print what is there (latest record / ring contents) and exit")
        else:
            p.add_argument("--window", type=int_at_least(2), default=1000,
                           help="records in the rate window (at least 2: a rate needs two)")
            p.add_argument("--every", type=positive_float, default=1.0, metavar="S",
                           help="print every S seconds")


def _buses() -> list[str]:
    """The namespaces that have a bus segment on this machine."""
    from ballu_rt.bus import Bus

    folder = Path(Bus.path("x")).parent
    return sorted(p.name.removeprefix("ballu.") for p in folder.glob("ballu.*") if p.is_file())


def _namespace(args: argparse.Namespace) -> str:
    if args.namespace:
        return args.namespace
    buses = _buses()
    if args.without_namespace == "only" and len(buses) == 1:
        return buses[0]
    cmd = f"ballu-rt bus {args.bus_command}"
    if args.without_namespace == "only" and buses:
        raise BalluError(f"several buses exist ({', '.join(buses)}): choose one with -n NAMESPACE "
                         f"(e.g. `{cmd} -n {buses[0]} ...`)")
    there = f"buses: {', '.join(buses)}" if buses else \
        "there is no bus (`ballu-rt up` or `bus create` makes one)"
    raise BalluError(f"give a namespace: `{cmd} -n NAMESPACE` or BALLU_BUS=NAMESPACE ({there})")


def _create(args: argparse.Namespace) -> int:
    from ballu_rt.bus import Bus, ChannelTable, SegmentExists
    from ballu_rt.config.paths import channels_file

    ns = _namespace(args)
    table = ChannelTable.load(args.channels or channels_file())
    mode = {} if args.mode is None else {"mode": args.mode}
    try:
        bus = Bus.create(ns, table, replace_stale=args.replace_stale, **mode)
    except SegmentExists as err:
        p = Bus.probe(ns)
        if not p["exists"] or not p["stale"]:
            raise
        raise BalluError(f"bus segment {Bus.path(ns)} already exists, unused: nobody is attached to it "
                         f"(its creator, pid {p['creator_pid']}, has exited); replace it with `ballu-rt bus "
                         f"create -n {ns} --replace-stale` or remove it with `ballu-rt bus remove -n {ns}`"
                         ) from err
    h = bus.header()
    print(f"created {h['path']}: {len(table)} channels, {h['size']} bytes, schema {h['schema_hash']:016x}; "
          f"it stays until `ballu-rt bus remove -n {ns}` (or `ballu-rt up` of namespace {ns} replaces it)")
    return 0


def _remove(args: argparse.Namespace) -> int:
    from ballu_rt.bus import Bus

    ns = _namespace(args)
    Bus.remove(ns)
    print(f"removed {Bus.path(ns)}")
    return 0


def _alive(pid: int, alive: bool, gone: str = "dead") -> str:
    return "-" if pid == 0 else f"{pid} ({'alive' if alive else gone})"


def _age(last_write_ns: int, now_ns: int) -> str:
    if last_write_ns == 0:
        return "never"
    age = (now_ns - last_write_ns) / 1e9
    if age < 1e-3:
        return f"{age * 1e6:.0f} us"
    if age < 1:
        return f"{age * 1e3:.1f} ms"
    if age < 120:
        return f"{age:.1f} s"
    return f"{age / 60:.0f} min"


def _segment_line(bus: Any) -> str:
    h = bus.header()
    creator = _alive(h["creator_pid"], h["creator_alive"], "exited")  # `bus create` exits: not a failure
    others = h["attached"] - 1  # this command is attached too
    note = ""
    if h["removed"]:
        note = "  [REMOVED: processes still attached to it use a dead bus]"
    elif others == 0 and not h["creator_alive"]:
        note = ("  (unused: kept until `ballu-rt bus remove`; `ballu-rt up` or `bus create --replace-stale` "
                "may replace it)")
    return (f"bus {h['namespace']}: {h['path']}, {h['size']} bytes, {h['channel_count']} channels, "
            f"schema {h['schema_hash']:016x}, creator {creator}, {others} other process"
            f"{'' if others == 1 else 'es'} attached{note}")


def _attach_or_explain(ns: str) -> Any:
    from ballu_rt.bus import Bus, CorruptSegment

    try:
        return Bus.attach(ns)
    except CorruptSegment:
        p = Bus.probe(ns)
        print(f"{Bus.path(ns)}: {p['size']} bytes, owner uid {p['owner_uid']}, mode {p['mode']:04o}, "
              f"complete {p['complete']}, creator {_alive(p['creator_pid'], p['creator_alive'])}",
              file=sys.stderr)
        raise


def _list(args: argparse.Namespace) -> int:
    if args.namespace is None:
        return _list_all(args.json)
    bus = _attach_or_explain(args.namespace)
    if args.json:
        print(json.dumps({"header": bus.header(), "channels": bus.info()}, indent=2))
        return 0
    _list_one(bus)
    return 0


def _list_all(as_json: bool) -> int:
    """Every bus of the machine, one after the other; one that cannot be read is a line saying why (and the
    exit status is 1)."""
    from ballu_rt.bus import Bus, BusError

    buses = _buses()
    if not buses:
        raise BalluError("there is no bus on this machine (`ballu-rt up` or `ballu-rt bus create` makes one)")
    out: list[dict[str, Any]] = []
    failed = 0
    for i, ns in enumerate(buses):
        try:
            bus = Bus.attach(ns)
        except BusError as err:
            failed += 1
            if as_json:
                out.append({"namespace": ns, "error": str(err)})
            else:
                print(f"{'' if i == 0 else chr(10)}bus {ns}: {Bus.path(ns)}: cannot be read: {err}")
            continue
        if as_json:
            out.append({"header": bus.header(), "channels": bus.info()})
            continue
        if i:
            print()
        _list_one(bus)
    if as_json:
        print(json.dumps(out, indent=2))
    return 1 if failed else 0


def _list_one(bus: Any) -> None:
    from ballu_rt._core.bus import monotonic_ns

    info = bus.info()
    now = monotonic_ns()
    rows = [("CHANNEL", "KIND", "CAPACITY", "SEQ", "LAST WRITE", "WRITER", "LOST", "")]
    for c in info:
        note = ""
        if c["writing"] and c["writer_pid"] and not c["writer_alive"]:
            note = "writer died mid-write (readers keep the last whole record)"
        elif c["takeovers"]:
            note = f"{c['takeovers']} takeover(s)"
        stream = c["kind"] == "stream"
        rows.append((c["name"], c["kind"], str(c["capacity"]) if stream else "-", str(c["seq"]),
                     _age(c["last_write_ns"], now), _alive(c["writer_pid"], c["writer_alive"]),
                     str(c["lost_total"]) if c["kind"] == "stream" else "-", note))
    print(_segment_line(bus))
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    for r in rows:
        print("  ".join(cell.ljust(w) for cell, w in zip(r, widths, strict=True)).rstrip())
    from ballu_rt.cli.supervisor import format_link, link_status

    link = link_status(bus.header()["namespace"]) if any(c["name"] == "link" for c in info) else None
    if link is not None:  # the sync daemon's newest link record: the mirrored channels' freshness at a glance
        print(format_link(link))


def _c_type(dtype: str) -> str:
    return {"bool": "bool", "float32": "float", "float64": "double"}.get(dtype, f"{dtype}_t")


def _inspect(args: argparse.Namespace) -> int:
    bus = _attach_or_explain(_namespace(args))
    table = bus.table
    if args.json:
        channels = [{"name": ch.name, "kind": ch.kind, "capacity": ch.capacity, "record_size": ch.record_size,
                     "fields": [{"name": f.name, "dtype": f.dtype, "shape": list(f.shape), "offset": f.offset,
                                 "size": f.size} for f in ch.fields]}
                    for ch in (table.channel(n) for n in table.channels())]
        print(json.dumps({"header": bus.header(), "channels": channels}, indent=2))
        return 0
    print(_segment_line(bus))
    for name in table.channels():
        ch = table.channel(name)
        cap = f", capacity {ch.capacity}" if ch.kind == "stream" else ""
        if args.c_struct:
            print(f"\n// {ch.kind}{cap}\nstruct {name} {{  // {ch.record_size} bytes")
            for f in ch.fields:
                dims = "".join(f"[{d}]" for d in f.shape)
                print(f"  {_c_type(f.dtype)} {f.name}{dims};  // offset {f.offset}")
            print("};")
            continue
        print(f"\n{name}: {ch.kind}{cap}, record {ch.record_size} bytes")
        for f in ch.fields:
            print(f"  {f.offset:6d}  {f.type_text:<16} {f.name}")
    return 0


def _format_value(value: Any) -> str:
    import numpy as np

    if isinstance(value, np.ndarray):
        if value.dtype.kind == "f":
            return np.array2string(value, precision=6, separator=", ", max_line_width=10**6)
        return np.array2string(value, separator=", ", max_line_width=10**6, threshold=32)
    if isinstance(value, np.floating):
        return f"{float(value):.6g}"
    return str(value.item() if hasattr(value, "item") else value)


def _text_fields(dtype: Any) -> set[str]:
    """The fields that hold text: every ``uint8[N]`` field (``ballu_rt.bus.text``'s convention)."""
    import numpy as np

    return {n for n in dtype.names if dtype[n].subdtype is not None
            and dtype[n].subdtype[0] == np.uint8 and len(dtype[n].shape) == 1}


def _format_text(value: Any) -> str:
    from ballu_rt.bus.text import decode_text

    return json.dumps(decode_text(value), ensure_ascii=False)


class _Stop:
    """--count / --duration bookkeeping, shared by echo and hz."""

    def __init__(self, count: int | None, duration: float | None) -> None:
        self.count, self.seen = count, 0
        self.deadline = time.monotonic() + duration if duration is not None else None

    def timeout(self, cap: float = 0.25) -> float:
        if self.deadline is None:
            return cap
        return max(0.0, min(cap, self.deadline - time.monotonic()))

    def done(self) -> bool:
        if self.count is not None and self.seen >= self.count:
            return True
        return self.deadline is not None and time.monotonic() >= self.deadline


def _echo(args: argparse.Namespace) -> int:
    bus = _attach_or_explain(_namespace(args))
    reader = bus.reader(args.channel, start=args.start) if bus.table.channel(args.channel).kind == "stream" \
        else bus.reader(args.channel)
    names = list(bus.dtype(args.channel).names)
    if args.fields:
        wanted = [f.strip() for f in args.fields.split(",") if f.strip()]
        unknown = [f for f in wanted if f not in names]
        if unknown:
            raise BalluError(f"channel {args.channel!r} has no field {unknown[0]!r} "
                             f"(fields: {', '.join(names)})")
        names = wanted
    stop = _Stop(args.count, args.duration)
    text = _text_fields(bus.dtype(args.channel))

    def show(record: Any, seq: int, t_ns: int) -> None:
        fields = ", ".join(f"{n}={_format_text(record[n]) if n in text else _format_value(record[n])}"
                           for n in names)
        print(f"[{args.channel} #{seq} t={t_ns / 1e9:.6f}] {fields}", flush=True)
        stop.seen += 1

    try:
        if reader.kind == "latest":
            if args.no_wait:
                s = reader.read()
                if s is not None:
                    show(s.record, s.seq, s.t_ns)
                return 0
            s = reader.read()  # the current record first, as `ros2 topic echo` does for latched topics
            if s is not None:
                show(s.record, s.seq, s.t_ns)
            while not stop.done():
                s = reader.wait(timeout_s=stop.timeout())
                if s is not None:
                    show(s.record, s.seq, s.t_ns)
        else:
            while not stop.done():
                b = reader.read_new() if args.no_wait else reader.wait(timeout_s=stop.timeout())
                if b is None:
                    continue
                if b.lost:
                    print(f"[{args.channel}] ... {b.lost} records lost (overwritten before they were read)",
                          flush=True)
                for rec, seq, t in zip(b.records, b.seqs, b.t_ns, strict=True):
                    if stop.done():
                        break
                    show(rec, int(seq), int(t))
                if args.no_wait:
                    break
    except KeyboardInterrupt:
        pass
    return 0


def _hz(args: argparse.Namespace) -> int:
    import numpy as np

    bus = _attach_or_explain(_namespace(args))
    reader = bus.reader(args.channel)
    stop = _Stop(args.count, args.duration)
    seqs: list[int] = []
    stamps: list[int] = []
    next_print = time.monotonic() + args.every
    printed = False

    def report() -> None:
        nonlocal printed
        if len(stamps) < 2:
            print(f"{args.channel}: no new records", flush=True)
            return
        t = np.asarray(stamps[-args.window:], dtype=np.int64)
        s = np.asarray(seqs[-args.window:], dtype=np.int64)
        span = (t[-1] - t[0]) / 1e9
        rate = (s[-1] - s[0]) / span if span > 0 else math.inf
        dt = np.diff(t) / 1e9 / np.maximum(np.diff(s), 1)
        missed = int((np.diff(s) - 1).sum())
        print(f"{args.channel}: average rate {rate:.3f} Hz\n"
              f"\tmin: {dt.min():.6f}s max: {dt.max():.6f}s std dev: {dt.std():.6f}s window: {len(t)}"
              + (f"  (skipped {missed} records: latest reader slower than the writer)" if missed else ""),
              flush=True)
        printed = True

    try:
        while not stop.done():
            if reader.kind == "latest":
                s = reader.wait(timeout_s=stop.timeout())
                if s is not None:
                    seqs.append(s.seq)
                    stamps.append(s.t_ns)
                    stop.seen += 1
            else:
                b = reader.wait(timeout_s=stop.timeout())
                if b is not None:
                    seqs.extend(int(x) for x in b.seqs)
                    stamps.extend(int(x) for x in b.t_ns)
                    stop.seen += len(b)
            if len(seqs) > 4 * args.window:
                del seqs[:-args.window], stamps[:-args.window]
            if time.monotonic() >= next_print:
                report()
                next_print += args.every
    except KeyboardInterrupt:
        pass
    if not printed or stop.done():
        report()
    return 0
