"""The launch file: which processes make up a robot, how they start, and what they read and write.

A launch file is checked completely before anything starts — YAML syntax, unknown keys, missing modules or
commands, duplicate names, dependency cycles, channels nobody writes — and every mistake is a ConfigError that
names the file, the line and the key. The result is a typed, immutable ``LaunchConfig`` whose processes are in
start order (dependencies first, otherwise file order).

A process's channels are declared here, once: ``reads`` and ``writes`` list the node's *roles* (its ports:
``ballu_rt.node``), each connected to the channel of the same name unless ``remap`` connects it to another
(``remap: {state: sim_truth}`` runs a controller on the simulator's truth). The node asks for its readers and
writers by role; the supervisor hands it the connections (``BALLU_PORTS``). ``reads`` is what it reads,
``writes`` what it writes: one writer per channel, and every channel read has a writer.

Example::

    namespace: sim                  # the bus is /dev/shm/ballu.sim
    channels: channels.yaml         # the channel table, relative to this file
    clock: sim                      # time base of the nodes and of `up --duration`: sim | wall
    processes:
      controller:
        module: ballu_rt.nodes.controller
        rate_hz: 100
        reads: [state]
        writes: [knee_cmd]
      sim_bridge:
        module: ballu_rt.nodes.sim_bridge
        after: [controller]
        writes: [clock, sim_truth]
        reads: [knee_cmd]
        remap: {sim_truth: state}     # the bridge's truth is the controller's state: a perfect estimator
        restart: {policy: on-failure, backoff_s: 0.5, max_restarts: 5, window_s: 60}
"""

from __future__ import annotations

import dataclasses
import importlib.util
import math
import os
import re
import shutil
import string
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from ballu_rt.config import LocatedDict, LocatedList, load_yaml
from ballu_rt.errors import ConfigError
from ballu_rt.supervisor.control_socket import AGENT_SOCKET_STEM
from ballu_rt.supervisor.restart_policy import Policy, RestartPolicy
from ballu_rt.sync.config import SyncConfig, parse_sync

NAME_RE = re.compile(r"^[a-z][a-z0-9_]*$")
EVENTS_CHANNEL = "events"   # written by the supervisor unless a process or an outside writer claims it
REMOTE_EVENTS_CHANNEL = "robot_events"  # the robot's events on a workstation, written by its sync daemon
SUPERVISOR = "<supervisor>"
CLOCKS = ("wall", "sim")
# Placeholders allowed in args, command and env values; filled in when the run starts.
PLACEHOLDERS = frozenset({"run_dir", "namespace", "config_dir", "launch_file", "python", "name"})

TOP_KEYS = frozenset({"namespace", "channels", "clock", "run_dir", "stop_timeout_s", "stall_timeout_s",
                      "external_writers", "defaults", "processes", "after_stop", "description", "sync"})
PROCESS_KEYS = frozenset({"module", "command", "args", "env", "after", "heartbeat", "ready_timeout_s",
                          "rate_hz", "clock", "cpu_affinity", "rt_priority", "restart", "reads", "writes",
                          "remap", "required", "stop_timeout_s", "watchdog_s", "lockstep_with",
                          "description"})
DEFAULT_KEYS = frozenset({"env", "clock", "restart", "stop_timeout_s", "ready_timeout_s", "watchdog_s"})
RESTART_KEYS = frozenset({"policy", "backoff_s", "backoff_max_s", "max_restarts", "window_s",
                          "final_exit_codes", "reset_after_s"})
AFTER_STOP_KEYS = frozenset({"module", "command", "args", "timeout_s"})
#: A sim-clock run whose clock stands still this long (wall seconds) is stopped as hung (``stall_timeout_s``).
DEFAULT_STALL_TIMEOUT_S = 30.0
#: An ``after_stop`` command running longer than this is killed (``timeout_s``): plots and video take ~1 min.
DEFAULT_AFTER_STOP_TIMEOUT_S = 600.0
#: The highest ``rate_hz``. A node's period is a whole number of nanoseconds paced by the OS, whose timer
#: slack alone is 50 µs by default; 100 kHz (10 µs) is beyond any loop the supervisor runs, so a larger rate
#: is a typo (and above 1 GHz the period rounds to 0: a loop that spins).
MAX_RATE_HZ = 100_000.0


@dataclasses.dataclass(frozen=True)
class Where:
    """Where a process is defined, to point errors found later (at run time) at the file."""
    path: str
    line: int


@dataclasses.dataclass(frozen=True)
class ProcessSpec:
    """One supervised process, as the launch file describes it."""

    name: str
    module: str | None              # run as `python -m module` ...
    command: tuple[str, ...] | None  # ... or as this command
    args: tuple[str, ...] = ()
    env: Mapping[str, str] = dataclasses.field(default_factory=dict)
    after: tuple[str, ...] = ()       # started (and ready) before this one
    heartbeat: bool = True            # publishes a heartbeat on the bus: ready when the first one arrives
    ready_timeout_s: float = 30.0
    rate_hz: float | None = None
    clock: str = "wall"
    cpu_affinity: tuple[int, ...] | None = None
    rt_priority: int | None = None    # SCHED_FIFO priority 1..99, when permitted
    restart: RestartPolicy = dataclasses.field(default_factory=RestartPolicy)
    reads: Mapping[str, str] = dataclasses.field(default_factory=dict)   # role -> channel
    writes: Mapping[str, str] = dataclasses.field(default_factory=dict)  # role -> channel
    required: bool = False            # when it ends for good, the whole launch stops
    stop_timeout_s: float = 3.0       # SIGTERM → SIGKILL grace
    watchdog_s: float | None = None   # heartbeat older than this while running → killed and restarted
    lockstep_with: tuple[str, ...] = ()  # processes whose heartbeat acknowledges each of its clock ticks
    where: Where = Where("<config>", 0)

    def argv(self, subst: Mapping[str, str]) -> list[str]:
        """The command line, placeholders filled in."""
        return _argv(self.module, self.command, self.args, subst)

    def ports_json(self) -> str:
        """The connections handed to the node (``BALLU_PORTS``): ``{"reads": {role: channel}, ...}``."""
        import json

        return json.dumps({"reads": dict(self.reads), "writes": dict(self.writes)}, separators=(",", ":"))


@dataclasses.dataclass(frozen=True)
class AfterStop:
    """A command run once every process is down (e.g. plots from the log)."""
    module: str | None
    command: tuple[str, ...] | None
    args: tuple[str, ...]
    timeout_s: float = DEFAULT_AFTER_STOP_TIMEOUT_S

    def argv(self, subst: Mapping[str, str]) -> list[str]:
        return _argv(self.module, self.command, self.args, subst)


@dataclasses.dataclass(frozen=True)
class LaunchConfig:
    path: Path
    namespace: str
    channels_path: Path | None          # None: processes only, no bus
    table: Any                          # the ChannelTable of channels_path (parsed once), or None
    clock: str
    run_dir: str                        # relative to the working directory; a folder per run is made inside
    stop_timeout_s: float               # the whole orderly stop; whatever still runs then gets SIGKILL
    stall_timeout_s: float | None       # clock: sim — a clock standing still this long stops the run
    external_writers: tuple[str, ...]
    processes: tuple[ProcessSpec, ...]  # in start order
    after_stop: tuple[AfterStop, ...]
    supervisor_writes_events: bool = False
    sync: SyncConfig | None = None      # the sync daemon's channels and link (ballu_rt.sync.config)
    config_dir: Path | None = None      # what relative paths and {config_dir} mean; None: path's folder

    @property
    def base_dir(self) -> Path:
        """The folder the file's relative paths (channels, a sync key) and ``{config_dir}`` refer to: the
        launch file's own, or the one given to ``load_launch`` (a file sent to the robot's agent is checked
        and run against the robot's configuration folder)."""
        return self.config_dir if self.config_dir is not None else self.path.parent

    def process(self, name: str) -> ProcessSpec:
        for p in self.processes:
            if p.name == name:
                return p
        raise KeyError(name)

    @property
    def names(self) -> list[str]:
        return [p.name for p in self.processes]

    @property
    def channel_names(self) -> tuple[str, ...]:
        return tuple(sorted(self.table.channels())) if self.table is not None else ()

    def bus_table(self) -> Any:
        """The table the run's bus is laid out from: the channel table plus a heartbeat channel per node."""
        from ballu_rt.node.heartbeat import with_heartbeats, with_remote_heartbeats

        table = with_heartbeats(self.table, [p.name for p in self.processes if p.heartbeat])
        if self.sync is not None and self.sync.role == "workstation":  # the robot's, mirrored here
            table = with_remote_heartbeats(table, self.sync.heartbeats)
        return table


def fill(template: str, subst: Mapping[str, str]) -> str:
    return template.format_map(dict(subst))


def _argv(module: str | None, command: Sequence[str] | None, args: Sequence[str], subst: Mapping[str, str]
          ) -> list[str]:
    head = [sys.executable, "-m", module] if module else [fill(c, subst) for c in command or ()]
    return head + [fill(a, subst) for a in args]


def _check_placeholders(doc: LocatedDict | LocatedList, key: Any, value: str) -> None:
    try:
        fields = [f for _, f, _, _ in string.Formatter().parse(value) if f is not None]
    except ValueError as err:
        raise doc.error(key, f"bad placeholder in {value!r}: {err} (write {{{{ for a brace)") from None
    for f in fields:
        if f not in PLACEHOLDERS:
            raise doc.error(key, f"unknown placeholder {{{f}}} in {value!r} "
                                 f"(known: {', '.join('{' + p + '}' for p in sorted(PLACEHOLDERS))})")
    try:  # conversions and format specs ({run_dir!z}, {name:d}) fail only when filled: fill it now
        fill(value, {p: "x" for p in PLACEHOLDERS})
    except (ValueError, KeyError, IndexError, AttributeError, TypeError) as err:
        raise doc.error(key, f"bad placeholder in {value!r}: {err}") from None


def _str_list(doc: LocatedDict, key: str, *, placeholders: bool = False, default: Sequence[str] = ()
              ) -> tuple[str, ...]:
    if key not in doc:
        return tuple(default)
    value = doc[key]
    if isinstance(value, str) and key == "command":
        value_list = value.split()
        if not value_list:
            raise doc.error(key, "empty command")
        return tuple(value_list)
    if not isinstance(value, LocatedList):
        raise doc.error(key, f"expected a list, got {type(value).__name__} {value!r}")
    out = []
    for i, item in enumerate(value):
        if isinstance(item, bool) or not isinstance(item, str | int | float):
            raise value.error(i, f"expected a string, got {type(item).__name__} {item!r}")
        item = str(item)
        if "\0" in item:
            raise value.error(i, f"a NUL character cannot be passed to a process: {item!r}")
        if key == "command" and not item:
            raise value.error(i, "empty string in a command")
        if placeholders:
            _check_placeholders(value, i, item)
        out.append(item)
    return tuple(out)


def _text(doc: LocatedDict, key: str, default: Any = ..., *, empty: bool = False) -> Any:
    """A string value: not empty (unless ``empty``), no NUL (paths, module names and arguments cannot hold
    one)."""
    value = doc.get_typed(key, str, default)
    if not isinstance(value, str):
        return value  # the default
    if not value and not empty:
        raise doc.error(key, "must not be empty")
    if "\0" in value:
        raise doc.error(key, f"a NUL character is not allowed here: {value!r}")
    return value


def _positive(doc: LocatedDict, key: str, default: Any, *, allow_zero: bool = False,
              maximum: float | None = None) -> Any:
    """A finite number > 0 (>= 0 with ``allow_zero``), at most ``maximum``; NaN and ±inf are refused."""
    value = doc.get_typed(key, float, default)
    if value is None or key not in doc:
        return value
    if not math.isfinite(value):
        raise doc.error(key, f"must be a finite number, got {value}")
    if value < 0 or (value == 0 and not allow_zero):
        raise doc.error(key, f"must be {'>= 0' if allow_zero else '> 0'}, got {value:g}")
    if maximum is not None and value > maximum:
        raise doc.error(key, f"must be <= {maximum:g}, got {value:g}")
    return value


def _parse_restart(doc: Any, where: LocatedDict, key: str, base: RestartPolicy) -> RestartPolicy:
    if isinstance(doc, str):  # shorthand: `restart: always`
        doc_policy = doc
        try:
            return dataclasses.replace(base, policy=Policy(doc_policy))
        except ValueError:
            raise where.error(key, f"unknown restart policy {doc!r} (expected one of: "
                                   f"{', '.join(p.value for p in Policy)})") from None
    if not isinstance(doc, LocatedDict):
        raise where.error(key, "expected a mapping or a policy name")
    doc.check_keys(RESTART_KEYS)
    fields: dict[str, Any] = {}
    if "policy" in doc:
        try:
            fields["policy"] = Policy(doc.get_typed("policy", str))
        except ValueError:
            raise doc.error("policy", f"unknown restart policy {doc['policy']!r} (expected one of: "
                                      f"{', '.join(p.value for p in Policy)})") from None
    for k in ("backoff_s", "backoff_max_s", "window_s", "reset_after_s"):
        if k in doc:
            fields[k] = _positive(doc, k, None, allow_zero=k == "backoff_s")
    if "max_restarts" in doc:
        n = doc.get_typed("max_restarts", int)
        if n < 0:
            raise doc.error("max_restarts", f"must be >= 0, got {n}")
        fields["max_restarts"] = n
    if "final_exit_codes" in doc:
        codes = doc["final_exit_codes"]
        if not isinstance(codes, LocatedList):
            raise doc.error("final_exit_codes",
                            "expected a list of exit statuses (e.g. [2]; [] to retry every exit)")
        for i, code in enumerate(codes):
            if isinstance(code, bool) or not isinstance(code, int) or not 1 <= code <= 255:
                raise codes.error(i, f"expected an exit status in 1..255, got {code!r}")
        fields["final_exit_codes"] = tuple(codes)
    return dataclasses.replace(base, **fields)


def _parse_env(doc: LocatedDict, key: str, base: Mapping[str, str]) -> dict[str, str]:
    env = dict(base)
    if key not in doc:
        return env
    value = doc[key]
    if not isinstance(value, LocatedDict):
        raise doc.error(key, "expected a mapping of variable: value")
    for k, v in value.items():
        if not isinstance(k, str) or not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", k):
            raise value.error(k, f"not a valid environment variable name: {k!r}")
        if isinstance(v, bool) or not isinstance(v, str | int | float):
            raise value.error(k, f"expected a string, got {type(v).__name__} {v!r}")
        if "\0" in str(v):
            raise value.error(k, f"a NUL character cannot be in an environment variable: {v!r}")
        _check_placeholders(value, k, str(v))
        env[k] = str(v)
    return env


def _core_limit(name: str) -> int:
    """A limit of the bus's C++ core (``MAX_NAME_LENGTH``, ``MAX_NAMESPACE_LENGTH``): one source of truth."""
    from ballu_rt._core import bus as core

    return int(getattr(core, name))


def _check_module(doc: LocatedDict, module: str) -> None:
    try:
        found = importlib.util.find_spec(module) is not None
    except (ImportError, ValueError):
        found = False
    if not found:
        raise doc.error("module", f"no Python module named {module!r}")


def _check_command(doc: LocatedDict, command: tuple[str, ...]) -> None:
    exe = command[0]
    if any(c in exe for c in "{}"):
        return  # filled in at run time ({python}, {config_dir}/...): checked when spawned
    if shutil.which(exe) is None:
        raise doc.error("command", f"command not found: {exe!r} (not on PATH, or not executable)")


def _parse_process(name: str, doc: Any, top: LocatedDict, defaults: dict[str, Any],
                   channels: set[str] | None, top_clock: str) -> ProcessSpec:
    procs: LocatedDict = top["processes"]
    if not isinstance(doc, LocatedDict):
        raise procs.error(name, "expected a mapping (module or command, args, ...)")
    if not isinstance(name, str) or not NAME_RE.match(name):
        raise procs.error(name, f"process name {name!r} must match {NAME_RE.pattern} "
                                "(it names a log file and a heartbeat channel)")
    from ballu_rt.node.heartbeat import heartbeat_channel

    longest = _core_limit("MAX_NAME_LENGTH") - len(heartbeat_channel(""))
    if len(name) > longest:
        raise procs.error(name, f"a process name is at most {longest} characters (its heartbeat channel "
                                f"{heartbeat_channel('<name>')} is a bus channel name), got {len(name)}")
    doc.check_keys(PROCESS_KEYS)
    if ("module" in doc) == ("command" in doc):
        raise doc.error(None, f"process '{name}' needs exactly one of 'module' or 'command'")
    _text(doc, "description", None, empty=True)
    module = command = None
    if "module" in doc:
        module = _text(doc, "module")
        _check_module(doc, module)
    else:
        command = _str_list(doc, "command", placeholders=True)
        if not command:
            raise doc.error("command", "empty command")
        _check_command(doc, command)
    clock = doc.get_typed("clock", str, defaults.get("clock", top_clock))
    if clock not in CLOCKS:
        raise doc.error("clock", f"unknown clock {clock!r} (expected one of: {', '.join(CLOCKS)})")
    heartbeat = doc.get_typed("heartbeat", bool, module is not None)
    if heartbeat and channels is None:
        raise doc.error("heartbeat", "a heartbeat needs a bus: give the launch file a 'channels' table "
                                     "(or set heartbeat: false)")
    affinity = None
    if "cpu_affinity" in doc:
        value = doc["cpu_affinity"]
        if not isinstance(value, LocatedList) or not value:
            raise doc.error("cpu_affinity", "expected a non-empty list of CPU numbers")
        ncpu = os.cpu_count() or 1
        for i, cpu in enumerate(value):
            if isinstance(cpu, bool) or not isinstance(cpu, int) or cpu < 0:
                raise value.error(i, f"expected a CPU number >= 0, got {cpu!r}")
            if cpu >= ncpu:
                raise value.error(i, f"CPU {cpu} does not exist on this machine ({ncpu} CPUs: 0..{ncpu - 1})")
            if value.index(cpu) != i:
                raise value.error(i, f"CPU {cpu} is listed twice")
        affinity = tuple(value)
    rt_priority = doc.get_typed("rt_priority", int, None)
    if rt_priority is not None and not 1 <= rt_priority <= 99:
        raise doc.error("rt_priority", f"SCHED_FIFO priority must be in 1..99, got {rt_priority}")
    rate = _positive(doc, "rate_hz", None, maximum=MAX_RATE_HZ)
    restart = defaults["restart"]
    if "restart" in doc:
        restart = _parse_restart(doc["restart"], doc, "restart", restart)
    reads, writes = _ports(doc, name, channels)
    watchdog = _positive(doc, "watchdog_s", defaults.get("watchdog_s"))
    lockstep = _str_list(doc, "lockstep_with")
    if lockstep and channels is None:
        raise doc.error("lockstep_with", "lockstep needs a bus: give the launch file a 'channels' table")
    if watchdog is not None and not heartbeat:
        raise doc.error("watchdog_s", "a watchdog needs the process's heartbeat (heartbeat: true)")
    return ProcessSpec(
        name=name, module=module, command=command, args=_str_list(doc, "args", placeholders=True),
        env=_parse_env(doc, "env", defaults["env"]), after=_str_list(doc, "after"), heartbeat=heartbeat,
        ready_timeout_s=_positive(doc, "ready_timeout_s", defaults.get("ready_timeout_s", 30.0)),
        rate_hz=rate, clock=clock, cpu_affinity=affinity, rt_priority=rt_priority, restart=restart,
        reads=reads, writes=writes, required=doc.get_typed("required", bool, False),
        stop_timeout_s=_positive(doc, "stop_timeout_s", defaults["stop_timeout_s"]),
        watchdog_s=watchdog, lockstep_with=lockstep,
        where=Where(doc.path, procs.key_lines.get(name, doc.line)))


def _ports(doc: LocatedDict, name: str, channels: set[str] | None) -> tuple[dict[str, str], dict[str, str]]:
    """``reads`` and ``writes`` (role lists) with ``remap`` applied: role -> channel, each channel checked."""
    reads, writes = _str_list(doc, "reads"), _str_list(doc, "writes")
    for key, roles in (("reads", reads), ("writes", writes)):
        for i, role in enumerate(roles):
            if roles.index(role) != i:
                raise doc[key].error(i, f"role {role!r} is listed twice")
    remap: dict[str, str] = {}
    if "remap" in doc:
        value = doc["remap"]
        if not isinstance(value, LocatedDict):
            raise doc.error("remap", "expected a mapping of role: channel (e.g. {state: sim_truth})")
        for role, channel in value.items():
            if role not in reads and role not in writes:
                raise value.error(role, f"process '{name}' neither reads nor writes a role {role!r} "
                                        f"(its reads: {', '.join(reads) or 'none'}; writes: "
                                        f"{', '.join(writes) or 'none'})")
            if not isinstance(channel, str) or isinstance(channel, bool):
                raise value.error(role, f"expected a channel name, got {channel!r}")
            remap[role] = channel
    if (reads or writes) and channels is None:
        raise doc.error("reads" if reads else "writes", "channels need a bus: give the launch file a "
                                                        "'channels' table")
    out = []
    for key, roles in (("reads", reads), ("writes", writes)):
        ports = {role: remap.get(role, role) for role in roles}
        for i, role in enumerate(roles):
            channel = ports[role]
            if channels is not None and channel not in channels:
                where = (doc["remap"], role) if role in remap else (doc[key], i)
                raise where[0].error(where[1], f"no channel named {channel!r} in the channel table "
                                               f"({', '.join(sorted(channels))})")
        out.append(ports)
    written = list(out[1].values())
    for i, role in enumerate(writes):
        if written.count(out[1][role]) > 1:
            raise doc["writes"].error(i, f"two roles write channel {out[1][role]!r}")
    return out[0], out[1]


def _port_error(procs: LocatedDict, spec: ProcessSpec, key: str, role: str, message: str) -> ConfigError:
    """An error about a port, at its remap entry when it was remapped, else at its reads/writes item."""
    doc = procs[spec.name]
    remap = doc.get("remap")
    if isinstance(remap, LocatedDict) and role in remap:
        return remap.error(role, message)
    return doc[key].error(list(doc[key]).index(role), message)


def _start_order(procs: LocatedDict, specs: dict[str, ProcessSpec]) -> list[ProcessSpec]:
    """Dependencies first, otherwise file order; a cycle or an unknown name is an error at its 'after' key."""
    for spec in specs.values():
        for i, dep in enumerate(spec.after):
            if dep not in specs:
                raise procs[spec.name]["after"].error(i, f"unknown process {dep!r} "
                                                         f"(known: {', '.join(specs)})")
            if dep == spec.name:
                raise procs[spec.name]["after"].error(i, "a process cannot start after itself")
    order: list[ProcessSpec] = []
    state: dict[str, int] = {}  # 1 = on the current path, 2 = done

    def visit(name: str, path: list[str]) -> None:
        if state.get(name) == 2:
            return
        if state.get(name) == 1:
            cycle = [*path[path.index(name):], name]
            raise procs[name].error("after", f"dependency cycle: {' -> '.join(cycle)}")
        state[name] = 1
        for dep in specs[name].after:
            visit(dep, [*path, name])
        state[name] = 2
        order.append(specs[name])

    for name in specs:
        visit(name, [])
    return order


def _stall_timeout(doc: LocatedDict, clock: str) -> float | None:
    """``stall_timeout_s``: a number, or null for no stall check; only meaningful with ``clock: sim``."""
    if "stall_timeout_s" in doc and doc["stall_timeout_s"] is None:
        return None
    if clock != "sim":
        if "stall_timeout_s" in doc:
            raise doc.error("stall_timeout_s", "only a sim-clock run (clock: sim) has a clock that can stall")
        return None
    return _positive(doc, "stall_timeout_s", DEFAULT_STALL_TIMEOUT_S)


def load_launch(path: str | Path, config_dir: str | Path | None = None) -> LaunchConfig:
    """Parse and validate a launch file; raises ConfigError (file, line, key) on the first mistake.

    ``config_dir``: the folder its relative paths and ``{config_dir}`` refer to, instead of the file's own
    (``ballu-rt up FILE --config-dir DIR``; the robot's agent runs a launch file sent from a workstation
    against the robot's configuration folder this way)."""
    path = Path(path)
    given_dir = None if config_dir is None else Path(config_dir).resolve()
    if given_dir is not None and not given_dir.is_dir():
        raise ConfigError(f"the configuration folder {given_dir} does not exist", path=str(path))
    doc = load_yaml(path)
    if not isinstance(doc, LocatedDict):
        raise ConfigError("a launch file is a mapping (namespace, channels, processes, ...)", path=str(path),
                          line=1)
    doc.check_keys(TOP_KEYS, required={"namespace", "processes"})
    namespace = doc.get_typed("namespace", str)
    if not NAME_RE.match(namespace):
        raise doc.error("namespace", f"namespace {namespace!r} must match {NAME_RE.pattern}")
    if namespace == AGENT_SOCKET_STEM:
        raise doc.error("namespace", f"namespace {namespace!r} is reserved: the robot's agent listens on "
                                     f"<runtime dir>/{AGENT_SOCKET_STEM}.sock")
    longest = _core_limit("MAX_NAMESPACE_LENGTH")
    if len(namespace) > longest:
        raise doc.error("namespace", f"a namespace is at most {longest} characters (it names the bus "
                                     f"segment), got {len(namespace)}")
    _text(doc, "description", None, empty=True)
    config_dir = given_dir if given_dir is not None else path.resolve().parent
    channels_path = None
    channels: set[str] | None = None
    table = None
    if "channels" in doc:
        from ballu_rt.bus import ChannelTable

        channels_path = (config_dir / _text(doc, "channels")).resolve()
        if not channels_path.is_file():
            raise doc.error("channels", f"channel table not found: {channels_path}")
        table = ChannelTable.load(channels_path)  # the bus's own validation, with file/line/key
        channels = set(table.channels())
    clock = doc.get_typed("clock", str, "wall")
    if clock not in CLOCKS:
        raise doc.error("clock", f"unknown clock {clock!r} (expected one of: {', '.join(CLOCKS)})")
    if clock == "sim" and (channels is None or "clock" not in channels):
        raise doc.error("clock", "clock: sim needs a 'clock' channel in the channel table")

    defaults: dict[str, Any] = {"env": {}, "restart": RestartPolicy(), "stop_timeout_s": 3.0}
    if "defaults" in doc:
        d = doc["defaults"]
        if not isinstance(d, LocatedDict):
            raise doc.error("defaults", "expected a mapping")
        d.check_keys(DEFAULT_KEYS)
        defaults["env"] = _parse_env(d, "env", {})
        if "restart" in d:
            defaults["restart"] = _parse_restart(d["restart"], d, "restart", RestartPolicy())
        defaults["stop_timeout_s"] = _positive(d, "stop_timeout_s", 3.0)
        for k in ("ready_timeout_s", "watchdog_s"):
            if k in d:
                defaults[k] = _positive(d, k, None)
        if "clock" in d:
            defaults["clock"] = d.get_typed("clock", str)
            if defaults["clock"] not in CLOCKS:
                raise d.error("clock", f"unknown clock {defaults['clock']!r} (expected one of: "
                                       f"{', '.join(CLOCKS)})")

    # The sync section first: a workstation's mirrored robot heartbeats (robot_node_<name>) are channels of
    # this bus that its processes (the logger) may read.
    sync = parse_sync(doc["sync"], doc, "sync", table, config_dir, namespace) if "sync" in doc else None
    remote_beats: tuple[str, ...] = ()
    if sync is not None and sync.role == "workstation" and sync.heartbeats and channels is not None:
        from ballu_rt.node.heartbeat import remote_heartbeat_channel

        remote_beats = tuple(remote_heartbeat_channel(n) for n in sync.heartbeats)
        channels = channels | set(remote_beats)

    procs = doc["processes"]
    if not isinstance(procs, LocatedDict) or not procs:
        raise doc.error("processes", "expected a non-empty mapping of process name: description")
    specs = {name: _parse_process(name, spec, doc, defaults, channels, clock) for name, spec in procs.items()}

    for spec in specs.values():
        for i, partner in enumerate(spec.lockstep_with):
            where = procs[spec.name]["lockstep_with"]
            if partner not in specs:
                raise where.error(i, f"unknown process {partner!r} (known: {', '.join(specs)})")
            if partner == spec.name or spec.lockstep_with.index(partner) != i:
                raise where.error(i, f"process {partner!r} cannot be listed here "
                                     f"({'itself' if partner == spec.name else 'listed twice'})")
        for i, partner in enumerate(spec.lockstep_with):
            if not specs[partner].heartbeat:
                raise procs[spec.name]["lockstep_with"].error(
                    i, f"process {partner!r} has no heartbeat, which is how a lockstep partner acknowledges "
                       "a tick")

    external = _str_list(doc, "external_writers")
    if channels is not None:
        for i, ch in enumerate(external):
            if ch not in channels:
                raise doc["external_writers"].error(i, f"no channel named {ch!r} in the channel table")
    writer_of: dict[str, str] = {}
    for spec in specs.values():
        for role, ch in spec.writes.items():
            if ch in writer_of:
                raise _port_error(procs, spec, "writes", role,
                                  f"channel {ch!r} is already written by process '{writer_of[ch]}' "
                                  "(one writer per channel)")
            if ch in external:
                raise _port_error(procs, spec, "writes", role,
                                  f"channel {ch!r} is listed in external_writers")
            writer_of[ch] = spec.name
    for ch in remote_beats:  # written by the sync daemon, as it receives them
        writer_of.setdefault(ch, "<sync>")
    if channels is not None and EVENTS_CHANNEL in channels and EVENTS_CHANNEL not in writer_of \
            and EVENTS_CHANNEL not in external:
        writer_of[EVENTS_CHANNEL] = SUPERVISOR  # the supervisor's own log lines (process starts, exits, ...)
    for spec in specs.values():
        for role, ch in spec.reads.items():
            if ch not in writer_of and ch not in external:
                raise _port_error(procs, spec, "reads", role,
                                  f"channel {ch!r} is read by '{spec.name}' but no process writes it "
                                  "(add it to a process's 'writes', or to 'external_writers' if it comes "
                                  "from outside)")
    if clock == "sim" and "clock" not in writer_of and "clock" not in external:
        raise doc.error("clock", "clock: sim but no process writes the 'clock' channel")
    if channels is not None:
        from ballu_rt.node.heartbeat import RECORD, heartbeat_channel
        for name, spec in specs.items():
            if heartbeat_channel(name) in channels:
                raise procs.error(name, f"channel table already has a channel {heartbeat_channel(name)!r}, "
                                        "which the supervisor creates for this process's heartbeat")
            if spec.heartbeat and RECORD not in table.records():
                raise procs.error(name, f"process '{name}' has a heartbeat, but the channel table "
                                        f"{channels_path} has no record type '{RECORD}' for it")

    after_stop = []
    if "after_stop" in doc:
        seq = doc["after_stop"]
        if not isinstance(seq, LocatedList):
            raise doc.error("after_stop", "expected a list of {module|command, args}")
        for i, item in enumerate(seq):
            if not isinstance(item, LocatedDict):
                raise seq.error(i, "expected a mapping {module|command, args}")
            item.check_keys(AFTER_STOP_KEYS)
            if ("module" in item) == ("command" in item):
                raise seq.error(i, "needs exactly one of 'module' or 'command'")
            module = _text(item, "module", None)
            if module is not None:
                _check_module(item, module)
            command = _str_list(item, "command", placeholders=True) if "command" in item else None
            if command is not None:
                _check_command(item, command)
            after_stop.append(AfterStop(module, command, _str_list(item, "args", placeholders=True),
                                        _positive(item, "timeout_s", DEFAULT_AFTER_STOP_TIMEOUT_S)))

    if sync is not None and sync.role == "robot":
        for i, name in enumerate(sync.heartbeats):
            if name not in specs or not specs[name].heartbeat:
                why = "has no heartbeat" if name in specs else "is not a process of this file"
                raise doc["sync"]["heartbeats"].error(i, f"'{name}' {why}: only a process's heartbeat can be "
                                                         f"mirrored (known: {', '.join(specs)})")

    return LaunchConfig(
        path=path.resolve(), namespace=namespace, channels_path=channels_path, table=table, clock=clock,
        run_dir=_text(doc, "run_dir", f"out/{namespace}"),
        stop_timeout_s=_positive(doc, "stop_timeout_s", max(p.stop_timeout_s for p in specs.values())),
        stall_timeout_s=_stall_timeout(doc, clock), external_writers=external,
        processes=tuple(_start_order(procs, specs)), after_stop=tuple(after_stop),
        supervisor_writes_events=writer_of.get(EVENTS_CHANNEL) == SUPERVISOR, sync=sync,
        config_dir=given_dir)
