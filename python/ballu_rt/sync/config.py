"""The ``sync:`` configuration: which channels the sync daemon (``ballu-syncd``) mirrors between the robot and
the workstation, over which address, with which key.

A launch file may carry it as a top-level ``sync:`` section (checked by ``ballu-rt up FILE --check`` with the
rest of the file), or a file of its own (``config/sync.yaml``) holds just that section::

    sync:
      role: robot                  # robot (listens) | workstation (connects)
      listen: 0.0.0.0:7447         # the robot's side: an IP address to bind (0.0.0.0: every interface)
      connect: robot.local:7447    # the workstation's side: a host name or an IP address
      key_file: /etc/ballu-rt/sync.key   # the pre-shared key (`ballu-rt sync keygen`); relative: to this file
      up: [imu, tof, joint_enc, servo_cmd, state, events, sensor_health]   # robot -> workstation
      down: [knee_cmd, teleop]                                             # workstation -> robot
      # an entry {events: robot_events}: the robot's events written into the workstation's robot_events
      heartbeats: [sensor_poller, servo_driver]   # the robot's nodes whose heartbeat goes up (node_<name>),
                                   # kept on the workstation as robot_node_<name>: their rate, their age
      heartbeat_s: 0.2             # default 0.2; the peer is lost after PEER_TIMEOUT_HEARTBEATS of silence
      reconnect: {backoff_s: 0.2, backoff_max_s: 5.0}   # the defaults; doubled after each failed attempt

Every channel is one of the channel table's; a channel goes one way. An entry ``{FROM: TO}`` renames it on
the receiving host: the sender's channel FROM is written into the receiver's channel TO (``events`` has one
writer per bus, the supervisor, so the robot's arrive on the workstation as ``robot_events``); both are
channels of the table, with the same schema. The same file may serve both hosts (both ``listen`` and
``connect`` given; ``role`` picks the one used). Every mistake is a ConfigError naming the file, the line and
the key.

``SyncConfig.to_daemon_json()`` (``ballu-rt sync config FILE``) is what the daemon reads::

    {"version": 1,                      # DAEMON_JSON_VERSION: refuse another
     "role": "robot", "mode": "listen", # workstation: "connect"
     "address": "0.0.0.0", "port": 7447,          # the role's: listen (port 0: any) or connect (a name or IP)
     "key_file": "/etc/ballu-rt/sync.key",        # absolute when the file's was relative to its folder
     "namespace": "robot",              # the bus to attach to; null: the daemon's -n
     "channels": [{"name": "imu", "direction": "up",      # up: robot -> workstation; down: the other way
                   "action": "send",    # this host's part: send (read the local bus) | receive (write it)
                   "local": "imu",      # the channel on this host's bus (a receiver's rename: robot_events)
                   "kind": "stream", "capacity": 1024, "record_size": 40,
                   "fields": [{"name": "t_ns", "type": "int64", "offset": 0}, ...]}, ...],   # to compare
     "limits": {"heartbeat_s": 0.2, "peer_timeout_s": 1.0, "backoff_s": 0.2, "backoff_max_s": 5.0,
                "max_record_bytes": 640},           # the largest record mirrored: a frame bound
     "source": {"path": ".../onboard.yaml", "line": 40}}   # where the section is, for the daemon's errors
"""

from __future__ import annotations

import dataclasses
import ipaddress
import json
import math
import os
import re
from pathlib import Path
from typing import Any

from ballu_rt.config import LocatedDict, LocatedList, load_yaml
from ballu_rt.errors import ConfigError

ROLES = ("robot", "workstation")
SYNC_KEYS = frozenset({"role", "listen", "connect", "key_file", "up", "down", "heartbeats", "heartbeat_s",
                       "reconnect"})
RECONNECT_KEYS = frozenset({"backoff_s", "backoff_max_s"})
#: A file of its own: the section, and optionally the channel table it refers to (else the search path's).
FILE_KEYS = frozenset({"sync", "channels", "description"})
DEFAULT_HEARTBEAT_S = 0.2
DEFAULT_BACKOFF_S = 0.2
DEFAULT_BACKOFF_MAX_S = 5.0
#: A heartbeat less often than this is no heartbeat (a WiFi drop must be noticed within seconds).
MAX_HEARTBEAT_S = 10.0
#: The longest wait between two connection attempts.
MAX_BACKOFF_S = 600.0
#: The peer is lost (the connection closed, a reconnect begun) after this many heartbeat periods of silence.
PEER_TIMEOUT_HEARTBEATS = 5
#: The version of the JSON ``to_daemon_json`` writes; the daemon refuses one it does not know.
DAEMON_JSON_VERSION = 1

_NODE = re.compile(r"[a-z][a-z0-9_]*")
_LABEL = re.compile(r"(?!-)[A-Za-z0-9-]{1,63}(?<!-)")


@dataclasses.dataclass(frozen=True)
class SyncChannel:
    """One mirrored channel: its direction and what the daemon needs of the channel table to check the
    other side's (the handshake compares them channel by channel)."""
    name: str                                    # the sender's channel (the name on the wire)
    direction: str                               # "up": robot -> workstation, "down": workstation -> robot
    kind: str                                    # "latest" | "stream"
    capacity: int                                # a stream's ring (0 for latest)
    record_size: int
    fields: tuple[tuple[str, str, int], ...]     # (name, "dtype[shape]", offset)
    target: str = ""                             # the receiver's channel ("": the same name)

    @property
    def receiver_name(self) -> str:
        return self.target or self.name


@dataclasses.dataclass(frozen=True)
class SyncConfig:
    role: str
    listen: tuple[str, int] | None
    connect: tuple[str, int] | None
    key_file: Path
    channels: tuple[SyncChannel, ...]            # up first, then down, each in file order
    heartbeat_s: float = DEFAULT_HEARTBEAT_S
    backoff_s: float = DEFAULT_BACKOFF_S
    backoff_max_s: float = DEFAULT_BACKOFF_MAX_S
    namespace: str | None = None                 # the bus, when the section is part of a launch file
    heartbeats: tuple[str, ...] = ()             # the robot's nodes whose heartbeats are mirrored up
    path: str = "<sync>"
    line: int = 0

    @property
    def up(self) -> tuple[str, ...]:
        return tuple(c.name for c in self.channels if c.direction == "up")

    @property
    def down(self) -> tuple[str, ...]:
        return tuple(c.name for c in self.channels if c.direction == "down")

    @property
    def address(self) -> tuple[str, int]:
        """Where this host listens (robot) or connects to (workstation)."""
        address = self.listen if self.role == "robot" else self.connect
        assert address is not None  # the parser requires the role's address
        return address

    @property
    def sends(self) -> tuple[str, ...]:
        """The channels this host reads from its bus and sends (robot: up; workstation: down)."""
        return self.up if self.role == "robot" else self.down

    @property
    def receives(self) -> tuple[str, ...]:
        """The channels this host receives (their names on the wire: the sender's) and writes to its bus."""
        return self.down if self.role == "robot" else self.up

    @property
    def received(self) -> tuple[SyncChannel, ...]:
        direction = "down" if self.role == "robot" else "up"
        return tuple(c for c in self.channels if c.direction == direction)

    def recv_args(self) -> tuple[str, ...]:
        """``ballu-syncd --recv`` items: ``name``, or ``wire=local`` for a renamed channel."""
        return tuple(c.name if c.receiver_name == c.name else f"{c.name}={c.receiver_name}"
                     for c in self.received)

    @property
    def peer_timeout_s(self) -> float:
        return PEER_TIMEOUT_HEARTBEATS * self.heartbeat_s

    def summary(self) -> str:
        """One line for ``up --check``."""
        host, port = self.address
        verb = "listens on" if self.role == "robot" else "connects to"
        receives = [c.name if c.receiver_name == c.name else f"{c.name} as {c.receiver_name}"
                    for c in self.received]
        return (f"{self.role}, {verb} {format_address(host, port)}, key {self.key_file}; sends "
                f"{', '.join(self.sends) or 'nothing'}; receives {', '.join(receives) or 'nothing'}")

    def to_daemon_dict(self, namespace: str | None = None) -> dict[str, Any]:
        """What ``ballu-syncd`` reads. ``namespace`` (else the launch file's, else null: the daemon's
        ``-n``) is the bus it attaches to. Each channel says what this host does with it: ``send`` (read
        from the local bus, send to the peer) or ``receive`` (write what the peer sends)."""
        host, port = self.address
        sends = set(self.sends)
        return {
            "version": DAEMON_JSON_VERSION,
            "role": self.role,
            "mode": "listen" if self.role == "robot" else "connect",
            "address": host,
            "port": port,
            "key_file": str(self.key_file),
            "namespace": namespace if namespace is not None else self.namespace,
            "channels": [{"name": c.name, "direction": c.direction,
                          "action": "send" if c.name in sends else "receive",
                          "local": c.name if c.name in sends else c.receiver_name, "kind": c.kind,
                          "capacity": c.capacity, "record_size": c.record_size,
                          "fields": [{"name": n, "type": t, "offset": o} for n, t, o in c.fields]}
                         for c in self.channels],
            "limits": {"heartbeat_s": self.heartbeat_s, "peer_timeout_s": self.peer_timeout_s,
                       "backoff_s": self.backoff_s, "backoff_max_s": self.backoff_max_s,
                       "max_record_bytes": max((c.record_size for c in self.channels), default=0)},
            "source": {"path": self.path, "line": self.line},
        }

    def to_daemon_json(self, namespace: str | None = None, *, indent: int | None = 2) -> str:
        return json.dumps(self.to_daemon_dict(namespace), indent=indent) + "\n"


def format_address(host: str, port: int) -> str:
    return f"[{host}]:{port}" if ":" in host else f"{host}:{port}"


def _is_hostname(host: str) -> bool:
    labels = host.removesuffix(".").split(".")
    return len(host) <= 253 and all(_LABEL.fullmatch(label) for label in labels) and \
        not labels[-1].isdigit()  # 1.2.3.999 is a bad IP address, not a name


def parse_address(text: str, *, bind: bool) -> tuple[str, int]:
    """``HOST:PORT`` (``[IPv6]:PORT``) -> (host, port); ValueError saying what is wrong. To ``bind``, the
    host is an IP address and the port may be 0 (the system picks one); to connect, a host name or an IP
    address and a port 1..65535."""
    host, sep, port = text.rpartition(":")
    if not sep or not host:
        example = "0.0.0.0" if bind else "robot.local"
        raise ValueError(f"expected HOST:PORT, e.g. {example}:7447, got {text!r}")
    if host.startswith("["):
        if not host.endswith("]"):
            raise ValueError(f"an IPv6 address is written [ADDRESS]:PORT, got {text!r}")
        host = host[1:-1]
        try:
            if ipaddress.ip_address(host).version != 6:
                raise ValueError
        except ValueError:
            raise ValueError(f"not an IPv6 address: {host!r}") from None
    elif ":" in host:
        raise ValueError(f"an IPv6 address is written in brackets, [ADDRESS]:PORT, got {text!r}")
    lowest = 0 if bind else 1
    if not port.isascii() or not port.isdigit() or len(port) > 5 or not lowest <= int(port) <= 65535:
        raise ValueError(f"port must be a number in {lowest}..65535, got {port!r}")
    try:
        ipaddress.ip_address(host)
    except ValueError:
        if bind:
            raise ValueError(f"listen needs an IP address to bind (0.0.0.0: every interface, [::]: IPv6), "
                             f"got {host!r}") from None
        if not _is_hostname(host):
            raise ValueError(f"not a host name or an IP address: {host!r}") from None
    return host, int(port)


def _number(doc: LocatedDict, key: str, default: float, maximum: float) -> float:
    value = doc.get_typed(key, float, default)
    if not math.isfinite(value) or value <= 0:
        raise doc.error(key, f"must be a finite number > 0, got {value}")
    if value > maximum:
        raise doc.error(key, f"must be <= {maximum:g}, got {value:g}")
    return float(value)


def _same_schema(table: Any, a: str, b: str) -> str:
    """'' if channels a and b of the table have the same kind, capacity and fields, else the difference."""
    ca, cb = table.channel(a), table.channel(b)
    if ca.kind != cb.kind:
        return f"{a!r} is a {ca.kind} channel, {b!r} a {cb.kind} one"
    if ca.capacity != cb.capacity:
        return f"{a!r} holds {ca.capacity} records, {b!r} {cb.capacity}"
    fa = [(f.name, f.type_text, f.offset) for f in ca.fields]
    fb = [(f.name, f.type_text, f.offset) for f in cb.fields]
    if fa != fb:
        return f"their fields differ ({', '.join(n + ' ' + t for n, t, _ in fa)} vs " \
               f"{', '.join(n + ' ' + t for n, t, _ in fb)})"
    return ""


def _channel_list(doc: LocatedDict, key: str, table: Any) -> list[tuple[str, str, int]]:
    """(sender's name, receiver's name, index in the list) of each entry: ``name`` or ``{from: to}``."""
    if key not in doc or doc[key] is None:
        return []
    value = doc[key]
    if not isinstance(value, LocatedList):
        raise doc.error(key, f"expected a list of channel names, got {type(value).__name__} {value!r}")
    known = set(table.channels())
    out: list[tuple[str, str, int]] = []

    def check_name(name: Any, where: Any, at: Any) -> str:
        if not isinstance(name, str):
            raise where.error(at, f"expected a channel name, got {type(name).__name__} {name!r}")
        if name not in known:
            raise where.error(at, f"no channel named {name!r} in the channel table {table.source} "
                                  f"({', '.join(sorted(known))})")
        return name

    for i, item in enumerate(value):
        if isinstance(item, LocatedDict):
            if len(item) != 1:
                raise value.error(i, "a renamed channel is one mapping {SENDER_NAME: RECEIVER_NAME}, e.g. "
                                     f"{{events: robot_events}}, got {len(item)} keys")
            (name, target), = item.items()
            check_name(name, value, i)
            check_name(target, item, name)
            if target != name and (why := _same_schema(table, name, target)):
                raise item.error(name, f"cannot receive {name!r} into {target!r}: {why}")
        else:
            name = check_name(item, value, i)
            target = name
        if any(name == n for n, _, _ in out):
            raise value.error(i, f"channel {name!r} is listed twice")
        if any(target == t for _, t, _ in out):
            raise value.error(i, f"channel {target!r} receives two channels")
        out.append((name, target, i))
    return out


def _node_list(doc: LocatedDict, key: str) -> list[str]:
    """``heartbeats: [NODE, ...]``: names of the robot's processes (the launch file checks they exist)."""
    if key not in doc:
        return []
    value = doc[key]
    if not isinstance(value, LocatedList):
        raise doc.error(key, f"expected a list of the robot's process names, got {type(value).__name__}")
    out: list[str] = []
    for i, item in enumerate(value):
        if not isinstance(item, str) or not _NODE.fullmatch(item):
            raise value.error(i, f"expected a process name ({_NODE.pattern}), got {item!r}")
        if item in out:
            raise value.error(i, f"process {item!r} is listed twice")
        out.append(item)
    return out


def _address(doc: LocatedDict, key: str, required: bool) -> tuple[str, int] | None:
    if key not in doc:
        if required:
            what = "listens on" if key == "listen" else "connects to"
            raise doc.error(None, f"missing required key '{doc.child_path(key)}' (role "
                                  f"{doc.get('role')}: the address it {what})")
        return None
    text = doc.get_typed(key, str)
    try:
        return parse_address(text, bind=key == "listen")
    except ValueError as err:
        raise doc.error(key, str(err)) from None


def parse_sync(section: Any, parent: LocatedDict, key: str, table: Any, base_dir: str | os.PathLike[str],
               namespace: str | None = None) -> SyncConfig:
    """The ``sync:`` section ``parent[key]``, checked against the channel table ``table`` (a ChannelTable;
    None: a ConfigError, there is nothing to check the channels against); a relative ``key_file`` is
    relative to ``base_dir``. Every mistake is a ConfigError naming file, line and key."""
    if not isinstance(section, LocatedDict):
        raise parent.error(key, "expected a mapping (role, listen or connect, key_file, up, down, ...)")
    if table is None:
        raise parent.error(key, "sync needs a channel table: give the file a 'channels' table")
    section.check_keys(SYNC_KEYS, required={"role", "key_file"})
    role = section.get_typed("role", str)
    if role not in ROLES:
        raise section.error("role", f"unknown role {role!r} (expected robot, which listens, or workstation, "
                                    "which connects)")
    listen = _address(section, "listen", role == "robot")
    connect = _address(section, "connect", role == "workstation")
    key_text = section.get_typed("key_file", str)
    if not key_text.strip():
        raise section.error("key_file", "must not be empty (the pre-shared key: ballu-rt sync keygen)")
    if "\0" in key_text:
        raise section.error("key_file", f"a NUL character is not allowed in a path: {key_text!r}")
    try:
        key_file = Path(base_dir) / Path(key_text).expanduser()
    except RuntimeError:  # ~user of no such user, or no home
        raise section.error("key_file", f"cannot expand {key_text.split('/')[0]!r}: no such user's home "
                                        "folder") from None
    up, down = _channel_list(section, "up", table), _channel_list(section, "down", table)
    up_names = [n for n, _, _ in up]
    for name, _, i in down:
        if name in up_names:
            line = section["up"].item_lines[up[up_names.index(name)][2]]
            raise section["down"].error(i, f"channel {name!r} is in up too (line {line}): a channel is "
                                           "mirrored one way, up (robot -> workstation) or down")
    # On each host a channel is either read (sent) or written (received), not both.
    for host, sent, received, where in (("robot", up, down, "down"), ("workstation", down, up, "up")):
        reads = {n for n, _, _ in sent}
        for name, target, i in received:
            if target != name and target in reads:
                raise section[where].error(i, f"channel {target!r} is sent by the {host} and would be "
                                              f"written by what it receives of {name!r}: pick another "
                                              "channel")
    beats = _node_list(section, "heartbeats")
    if not up and not down and not beats:
        raise section.error(None, "nothing to mirror: list channels in 'up' (robot -> workstation) and/or "
                                  "'down' (workstation -> robot)")
    heartbeat = _number(section, "heartbeat_s", DEFAULT_HEARTBEAT_S, MAX_HEARTBEAT_S)
    backoff, backoff_max = DEFAULT_BACKOFF_S, DEFAULT_BACKOFF_MAX_S
    if "reconnect" in section:
        rc = section["reconnect"]
        if not isinstance(rc, LocatedDict):
            raise section.error("reconnect", "expected a mapping {backoff_s, backoff_max_s}")
        rc.check_keys(RECONNECT_KEYS)
        backoff = _number(rc, "backoff_s", DEFAULT_BACKOFF_S, MAX_BACKOFF_S)
        backoff_max = _number(rc, "backoff_max_s", max(DEFAULT_BACKOFF_MAX_S, backoff), MAX_BACKOFF_S)
        if backoff_max < backoff:
            raise rc.error("backoff_max_s" if "backoff_max_s" in rc else "backoff_s",
                           f"backoff_max_s ({backoff_max:g}) must be >= backoff_s ({backoff:g})")
    channels = []
    for direction, names in (("up", up), ("down", down)):
        for name, target, _ in names:
            info = table.channel(name)
            channels.append(SyncChannel(name, direction, info.kind, info.capacity, info.record_size,
                                        tuple((f.name, f.type_text, f.offset) for f in info.fields),
                                        target="" if target == name else target))
    if beats:  # node_<name> of the robot's bus, written as robot_node_<name> on the workstation's
        from ballu_rt.node import heartbeat as hb

        beat_table = hb.with_remote_heartbeats(hb.with_heartbeats(table, beats), beats)
        for name in beats:
            info = beat_table.channel(hb.heartbeat_channel(name))
            channels.append(SyncChannel(hb.heartbeat_channel(name), "up", info.kind, info.capacity,
                                        info.record_size,
                                        tuple((f.name, f.type_text, f.offset) for f in info.fields),
                                        target=hb.remote_heartbeat_channel(name)))
    return SyncConfig(role=role, listen=listen, connect=connect, key_file=key_file,
                      channels=tuple(channels), heartbeats=tuple(beats), heartbeat_s=heartbeat,
                      backoff_s=backoff, backoff_max_s=backoff_max, namespace=namespace, path=parent.path,
                      line=parent.key_lines.get(key, parent.line))


def load_sync(path: str | os.PathLike[str], table: Any = None) -> SyncConfig:
    """A sync file (``config/sync.yaml``: a ``sync:`` section, optionally ``channels:``, the channel table
    relative to the file) or a launch file with a ``sync:`` section (its ``channels``, its namespace; the
    rest of it is left to ``ballu-rt up --check``). The channel table: ``table``, else the file's (relative
    to it, else on the configuration search path), else the search path's (``paths.channels_file``)."""
    path = Path(path)
    doc = load_yaml(path)
    if not isinstance(doc, LocatedDict):
        raise ConfigError("a sync file is a mapping with a 'sync' section", path=str(path), line=1)
    launch = "processes" in doc or "namespace" in doc
    if not launch:
        doc.check_keys(FILE_KEYS, required={"sync"})
    elif "sync" not in doc:
        raise doc.error(None, "this launch file has no 'sync' section")
    base = path.resolve().parent
    if table is None:
        from ballu_rt.bus import ChannelTable

        if "channels" in doc:
            channels = doc.get_typed("channels", str)
            channels_path = base / channels
            if not channels_path.is_file() and not Path(channels).is_absolute():
                # a launch file run against another configuration folder (`ballu-rt up --config-dir`, the
                # robot's agent): its supervisor puts that folder first on the search path of its processes
                from ballu_rt.config.paths import config_dirs

                found = [d / channels for d in config_dirs() if (d / channels).is_file()]
                channels_path = found[0] if found else channels_path
            if not channels_path.is_file():
                raise doc.error("channels", f"channel table not found: {channels_path}")
            table = ChannelTable.load(channels_path)
        elif launch:
            raise doc.error("sync", "sync needs a channel table: give the launch file a 'channels' table")
        else:
            from ballu_rt.config.paths import channels_file

            table = ChannelTable.load(channels_file())
    namespace = doc.get("namespace") if launch and isinstance(doc.get("namespace"), str) else None
    return parse_sync(doc["sync"], doc, "sync", table, base, namespace=namespace)
