"""Every malformed launch file is refused before anything starts, naming file, line and key."""

from __future__ import annotations

import textwrap
from pathlib import Path

import pytest

from ballu_rt.errors import ConfigError
from ballu_rt.supervisor.config import load_launch
from ballu_rt.supervisor.restart_policy import Policy

CHANNELS = """\
channels:
  clock: {kind: latest, fields: {sim_time_ns: int64}}
  state: {kind: latest, fields: {x_m: float64}}
  servo_cmd: {kind: latest, fields: {knee_cmd: "int32[2]"}}
  teleop: {kind: latest, fields: {knee_cmd: "int32[2]"}}
"""

GOOD = """\
namespace: test
channels: channels.yaml
clock: sim
defaults:
  restart: {policy: on-failure, backoff_s: 0.1}
processes:
  bridge:
    command: [sleep, "5"]
    heartbeat: false
    after: [controller]
    writes: [clock, state]
    reads: [servo_cmd]
  controller:
    module: json.tool
    heartbeat: false
    rate_hz: 100
    reads: [state, teleop]
    writes: [servo_cmd]
    restart: always
    cpu_affinity: [0]
external_writers: [teleop]
"""


def write(tmp_path: Path, text: str, channels: str = CHANNELS) -> Path:
    (tmp_path / "channels.yaml").write_text(channels)
    path = tmp_path / "launch.yaml"
    path.write_text(textwrap.dedent(text))
    return path


def error_of(tmp_path: Path, text: str) -> ConfigError:
    with pytest.raises(ConfigError) as info:
        load_launch(write(tmp_path, text))
    return info.value


def test_good_file_parses_in_dependency_order(tmp_path: Path) -> None:
    cfg = load_launch(write(tmp_path, GOOD))
    assert cfg.names == ["controller", "bridge"]  # controller first: bridge starts after it
    ctrl = cfg.process("controller")
    assert ctrl.restart.policy is Policy.ALWAYS and ctrl.restart.backoff_s == 0.1  # defaults merged
    assert ctrl.cpu_affinity == (0,) and ctrl.rate_hz == 100.0 and ctrl.clock == "sim"
    assert cfg.process("bridge").command == ("sleep", "5")
    assert cfg.external_writers == ("teleop",)


def test_shipped_launch_files_are_valid() -> None:
    root = Path(__file__).resolve().parents[2] / "config"
    for path in sorted(root.glob("*.yaml")):
        if path.name != "channels.yaml":
            load_launch(path)


@pytest.mark.parametrize(("text", "line", "key", "words"), [
    ("namespace: test\nprocesses: {a: {command: [true]\n", 3, None, "YAML syntax error"),
    ("namespace: test\nprocesses:\n  a: {command: [sleep, '1']}\nrestrat: {}\n", 4, "restrat", "unknown key"),
    ("namespace: test\nprocesses:\n  a:\n    command: [sleep, '1']\n    rate: 10\n", 5, "processes.a.rate",
     "unknown key"),
    ("namespace: test\nprocesses:\n  a:\n    command: [sleep, '1']\n    restart: {policy: sometimes}\n", 5,
     "processes.a.restart.policy", "unknown restart policy"),
    ("namespace: test\nprocesses:\n  a:\n    module: ballu_rt.no_such_node\n", 4, "processes.a.module",
     "no Python module named 'ballu_rt.no_such_node'"),
    ("namespace: test\nprocesses:\n  a:\n    command: [no-such-program-xyz]\n", 4, "processes.a.command",
     "command not found"),
    ("namespace: test\nprocesses:\n  a: {command: [sleep, '1']}\n  a: {command: [sleep, '2']}\n", 4,
     "processes.a", "duplicate key (first at line 3)"),
    ("namespace: test\nprocesses:\n  a: {command: [sleep, '1'], after: [b]}\n"
     "  b: {command: [sleep, '1'], after: [c]}\n  c: {command: [sleep, '1'], after: [a]}\n", 3,
     "processes.a.after", "dependency cycle: a -> b -> c -> a"),
    ("namespace: test\nprocesses:\n  a:\n    command: [sleep, '1']\n    after: [ghost]\n", 5,
     "processes.a.after[0]", "unknown process 'ghost'"),
    ("namespace: test\nprocesses:\n  a: {command: [sleep, '1'], module: json}\n", 3, "processes.a",
     "exactly one of 'module' or 'command'"),
    ("namespace: test\nprocesses:\n  Bad-Name: {command: [sleep, '1']}\n", 3, "processes.Bad-Name",
     "must match"),
    ("namespace: test\nprocesses:\n  a:\n    command: [sleep, '1']\n    args: ['{rundir}']\n", 5,
     "processes.a.args[0]", "unknown placeholder {rundir}"),
    ("namespace: test\nprocesses:\n  a:\n    command: [sleep, '1']\n    rt_priority: 120\n", 5,
     "processes.a.rt_priority", "1..99"),
    ("namespace: test\nprocesses:\n  a:\n    command: [sleep, '1']\n    cpu_affinity: [4096]\n", 5,
     "processes.a.cpu_affinity[0]", "does not exist"),
    ("namespace: test\nprocesses:\n  a:\n    command: [sleep, '1']\n    stop_timeout_s: -1\n", 5,
     "processes.a.stop_timeout_s", "must be > 0"),
    ("processes:\n  a: {command: [sleep, '1']}\n", 1, None, "missing required key 'namespace'"),
])
def test_malformed_launch_files(tmp_path: Path, text: str, line: int, key: str | None, words: str) -> None:
    err = error_of(tmp_path, text)
    assert err.path == str(tmp_path / "launch.yaml")
    assert err.line == line, str(err)
    assert err.key == key, str(err)
    assert words in str(err)


CH = "namespace: test\nchannels: channels.yaml\nprocesses:\n"


@pytest.mark.parametrize(("procs", "line", "key", "words"), [
    # read by b, written by nobody
    ("  a: {command: [sleep, '1'], heartbeat: false, writes: [state]}\n"
     "  b:\n    command: [sleep, '1']\n    heartbeat: false\n    reads: [state, servo_cmd]\n", 8,
     "processes.b.reads[1]", "channel 'servo_cmd' is read by 'b' but no process writes it"),
    # two writers of one channel
    ("  a: {command: [sleep, '1'], heartbeat: false, writes: [state]}\n"
     "  b:\n    command: [sleep, '1']\n    heartbeat: false\n    writes: [state]\n", 8,
     "processes.b.writes[0]", "already written by process 'a'"),
    # a channel the table does not have
    ("  a:\n    command: [sleep, '1']\n    heartbeat: false\n    writes: [stat]\n", 7,
     "processes.a.writes[0]", "no channel named 'stat'"),
    # a remap of a role the process does not list
    ("  a:\n    command: [sleep, '1']\n    heartbeat: false\n    writes: [state]\n    remap: {stat: clock}\n",
     8, "processes.a.remap.stat", "neither reads nor writes a role 'stat'"),
    # remapped onto a channel the table does not have
    ("  a:\n    command: [sleep, '1']\n    heartbeat: false\n    writes: [state]\n    remap: {state: x}\n",
     8, "processes.a.remap.state", "no channel named 'x'"),
    # remapped onto a channel someone else writes: reported at the remap
    ("  a: {command: [sleep, '1'], heartbeat: false, writes: [clock]}\n"
     "  b:\n    command: [sleep, '1']\n    heartbeat: false\n    writes: [state]\n"
     "    remap: {state: clock}\n",
     9, "processes.b.remap.state", "already written by process 'a'"),
    ("  a:\n    command: [sleep, '1']\n    heartbeat: false\n    reads: [state, state]\n", 7,
     "processes.a.reads[1]", "listed twice"),
])
def test_channel_mistakes(tmp_path: Path, procs: str, line: int, key: str, words: str) -> None:
    err = error_of(tmp_path, CH + procs)
    assert (err.line, err.key) == (line, key), str(err)
    assert words in str(err)


def test_sim_clock_needs_a_clock_writer(tmp_path: Path) -> None:
    err = error_of(tmp_path, "namespace: test\nchannels: channels.yaml\nclock: sim\nprocesses:\n"
                             "  a: {command: [sleep, '1'], heartbeat: false}\n")
    assert (err.line, err.key) == (3, "clock") and "no process writes the 'clock' channel" in str(err)


def test_channels_file_errors_point_into_that_file(tmp_path: Path) -> None:
    path = write(tmp_path, "namespace: test\nchannels: channels.yaml\nprocesses:\n  a: {command: [true]}\n",
                 channels="channels:\n  clock: {kind: latest\n")
    with pytest.raises(ConfigError) as info:
        load_launch(path)
    assert info.value.path == str(tmp_path / "channels.yaml")


def test_missing_channel_table(tmp_path: Path) -> None:
    err = error_of(tmp_path, "namespace: test\nchannels: nope.yaml\nprocesses:\n  a: {command: [true]}\n")
    assert (err.line, err.key) == (2, "channels") and "channel table not found" in str(err)


def test_remap_connects_a_role_to_another_channel(tmp_path: Path) -> None:
    import json

    procs = ("  truth: {command: [sleep, '1'], heartbeat: false, writes: [servo_cmd]}\n"
             "  ctrl:\n    command: [sleep, '1']\n    heartbeat: false\n    reads: [state]\n"
             "    writes: [teleop]\n    remap: {state: servo_cmd}\n")
    cfg = load_launch(write(tmp_path, CH + procs))
    ctrl = cfg.process("ctrl")
    assert dict(ctrl.reads) == {"state": "servo_cmd"} and dict(ctrl.writes) == {"teleop": "teleop"}
    assert json.loads(ctrl.ports_json()) == {"reads": {"state": "servo_cmd"}, "writes": {"teleop": "teleop"}}


def test_a_heartbeat_needs_the_heartbeat_record(tmp_path: Path) -> None:
    err = error_of(tmp_path, CH + "  a: {module: json.tool}\n")
    assert (err.line, err.key) == (4, "processes.a") and "no record type 'heartbeat'" in str(err)


def test_the_supervisor_writes_events_unless_a_process_claims_them(tmp_path: Path) -> None:
    channels = CHANNELS + "  events: {kind: stream, capacity: 16, fields: {t_ns: int64}}\n"
    reader = "  r:\n    command: [sleep, '1']\n    heartbeat: false\n    reads: [events]\n"
    cfg = load_launch(write(tmp_path, CH + reader, channels=channels))
    assert cfg.supervisor_writes_events  # read, and nobody else writes it: the supervisor's log lines
    claim = "  w:\n    command: [sleep, '1']\n    heartbeat: false\n    writes: [events]\n"
    cfg = load_launch(write(tmp_path, CH + reader + claim, channels=channels))
    assert not cfg.supervisor_writes_events


# -- every number is finite and in range, every string usable: refused at load, naming file, line and key.
def _numbers_file(section: str, key: str, value: str) -> tuple[str, int, str]:
    """A valid launch file with ``key: value`` in ``section``; (text, line of the key, dotted key)."""
    lines = ["namespace: test", "stop_timeout_s: 5", "defaults:", "  stop_timeout_s: 3", "  restart:",
             "    policy: on-failure", "processes:", "  a:", "    command: [sleep, '1']",
             "    heartbeat: false", "    restart:", "      policy: always"]
    where = {"top": (1, "", 0), "defaults": (3, "defaults.", 2),
             "defaults.restart": (5, "defaults.restart.", 4), "process": (9, "processes.a.", 4),
             "process.restart": (11, "processes.a.restart.", 6)}
    after, prefix, indent = where[section]
    lines.insert(after + 1, " " * indent + f"{key}: {value}")
    lines = [ln for i, ln in enumerate(lines) if i == after + 1 or not ln.lstrip().startswith(f"{key}:")]
    line = lines.index(" " * indent + f"{key}: {value}") + 1
    return "\n".join(lines) + "\n", line, prefix + key


FLOAT_KEYS = [("top", "stop_timeout_s"),
              *[("defaults", k) for k in ("stop_timeout_s", "ready_timeout_s", "watchdog_s")],
              *[("process", k) for k in ("rate_hz", "ready_timeout_s", "stop_timeout_s", "watchdog_s")],
              *[(s, k) for s in ("defaults.restart", "process.restart")
                for k in ("backoff_s", "backoff_max_s", "window_s", "reset_after_s")]]


@pytest.mark.parametrize(("section", "key"), FLOAT_KEYS, ids=[f"{s}.{k}" for s, k in FLOAT_KEYS])
@pytest.mark.parametrize("value", [".nan", ".inf", "-.inf", ".NaN", "1e999", "1" + "0" * 400, "true", "'5'"])
def test_float_keys_refuse_non_finite_and_non_numbers(tmp_path: Path, section: str, key: str,
                                                      value: str) -> None:
    text, line, dotted = _numbers_file(section, key, value)
    err = error_of(tmp_path, text)
    assert (err.path, err.line, err.key) == (str(tmp_path / "launch.yaml"), line, dotted), str(err)
    assert any(w in str(err) for w in ("finite", "too large", "expected float")), str(err)


@pytest.mark.parametrize(("section", "key"), FLOAT_KEYS, ids=[f"{s}.{k}" for s, k in FLOAT_KEYS])
def test_float_keys_accept_a_plain_number(tmp_path: Path, section: str, key: str) -> None:
    text, _, _ = _numbers_file(section, key, "2")
    if key == "watchdog_s":  # the value passes; the file's process has no heartbeat to watch
        assert "needs the process's heartbeat" in str(error_of(tmp_path, text))
    else:
        load_launch(write(tmp_path, text))


@pytest.mark.parametrize(("section", "key", "value", "words"), [
    ("process", "rate_hz", "1.0e+6", "<= 100000"),
    ("process", "rate_hz", "1e6", "write it as 1.0e+6"),
    ("process", "rate_hz", "2.5e3", "write it as 2.5e+3"),
    ("process", "rate_hz", "0", "> 0"),
    ("process.restart", "backoff_s", "-0.1", ">= 0"),
    ("process.restart", "window_s", "0", "> 0"),
    ("process.restart", "max_restarts", "-1", ">= 0"),
    ("process.restart", "max_restarts", "2.5", "expected int"),
    ("process.restart", "max_restarts", "true", "expected int"),
    ("defaults.restart", "max_restarts", "1e3", "expected int"),
    ("process", "rt_priority", "true", "expected int"),
    ("process", "rt_priority", "0", "1..99"),
    ("process", "cpu_affinity", "[true]", "CPU number"),
    ("process", "cpu_affinity", "[-1]", "CPU number"),
    ("process", "cpu_affinity", "[0, 0]", "listed twice"),
    ("process", "cpu_affinity", "[]", "non-empty"),
    ("process", "heartbeat", "1", "expected bool"),
    ("process", "required", "'yes'", "expected bool"),
    ("process.restart", "final_exit_codes", "2", "expected a list of exit statuses"),
    ("process.restart", "final_exit_codes", "[0]", "exit status in 1..255"),
    ("process.restart", "final_exit_codes", "[true]", "exit status in 1..255"),
    ("top", "stall_timeout_s", "5", "only a sim-clock run"),
])
def test_counts_and_flags_are_checked(tmp_path: Path, section: str, key: str, value: str, words: str) -> None:
    text, line, dotted = _numbers_file(section, key, value)
    err = error_of(tmp_path, text)
    assert err.line == line and (err.key or "").startswith(dotted), str(err)
    assert words in str(err)


P = "namespace: test\nprocesses:\n  a: "


@pytest.mark.parametrize(("text", "line", "key", "words"), [
    ('namespace: test\nrun_dir: ""\nprocesses:\n  a: {command: [sleep, "1"]}\n', 2, "run_dir", "empty"),
    ('namespace: test\nchannels: ""\nprocesses:\n  a: {command: [sleep, "1"]}\n', 2, "channels", "empty"),
    ('namespace: test\nchannels: "a\\0b"\nprocesses:\n  a: {command: [sleep, "1"]}\n', 2, "channels",
     "NUL"),
    ('namespace: test\nrun_dir: "out\\0"\nprocesses:\n  a: {command: [sleep, "1"]}\n', 2, "run_dir", "NUL"),
    (P + '{command: [sleep, "1\\0"]}\n', 3, "processes.a.command[1]", "NUL"),
    (P + '{command: ["sl\\0eep"]}\n', 3, "processes.a.command[0]", "NUL"),
    (P + '{command: [sleep], args: ["\\0"]}\n', 3, "processes.a.args[0]", "NUL"),
    (P + '{command: [sleep], env: {X: "a\\0"}}\n', 3, "processes.a.env.X", "NUL"),
    (P + '{module: ""}\n', 3, "processes.a.module", "empty"),
    (P + '{command: [""]}\n', 3, "processes.a.command[0]", "empty"),
    (P + '{command: "   "}\n', 3, "processes.a.command", "empty command"),
    (P + '{command: [sleep, "{run_dir!z}"]}\n', 3, "processes.a.command[1]", "bad placeholder"),
    (P + '{command: [sleep], args: ["{run_dir:d}"]}\n', 3, "processes.a.args[0]", "bad placeholder"),
    (P + '{command: [sleep], env: {X: "{name!a:>{x}}"}}\n', 3, "processes.a.env.X", "placeholder"),
    ('namespace: test\ndescription: [a]\nprocesses:\n  a: {command: [sleep]}\n', 2, "description",
     "expected str"),
    (P + '{command: [sleep], description: 5}\n', 3, "processes.a.description", "expected str"),
    (f'namespace: {"n" * 49}\nprocesses:\n  a: {{command: [sleep]}}\n', 1, "namespace", "at most 48"),
    (f'namespace: test\nprocesses:\n  {"p" * 59}: {{command: [sleep]}}\n', 3, f"processes.{'p' * 59}",
     "at most 58"),
])
def test_strings_are_usable(tmp_path: Path, text: str, line: int, key: str, words: str) -> None:
    err = error_of(tmp_path, text)
    assert (err.line, err.key) == (line, key), str(err)
    assert words in str(err), str(err)


def test_longest_names_are_fine(tmp_path: Path) -> None:
    cfg = load_launch(write(tmp_path, f'namespace: {"n" * 48}\nchannels: channels.yaml\nprocesses:\n'
                                      f'  {"p" * 58}: {{command: [sleep], heartbeat: false}}\n'))
    assert cfg.names == ["p" * 58]


def test_the_failure_handling_keys(tmp_path: Path) -> None:
    """final_exit_codes, lockstep_with, stall_timeout_s, the run's stop_timeout_s, after_stop timeout_s."""
    from ballu_rt.supervisor.config import DEFAULT_STALL_TIMEOUT_S

    cfg = load_launch(write(tmp_path, GOOD))
    assert cfg.process("controller").restart.final_exit_codes == (2,)
    assert cfg.stall_timeout_s == DEFAULT_STALL_TIMEOUT_S
    assert cfg.stop_timeout_s == 3.0  # default: the longest process stop_timeout_s
    text = GOOD.replace("clock: sim\n", "clock: sim\nstall_timeout_s: null\nstop_timeout_s: 7\n")
    text = text.replace("restart: always", "restart: {policy: always, final_exit_codes: [2, 78]}")
    text += "after_stop:\n  - {command: [sleep, '1'], timeout_s: 2.5}\n"
    cfg = load_launch(write(tmp_path, text))
    assert cfg.stall_timeout_s is None and cfg.stop_timeout_s == 7.0
    assert cfg.process("controller").restart.final_exit_codes == (2, 78)
    assert cfg.after_stop[0].timeout_s == 2.5


@pytest.mark.parametrize(("value", "words"), [
    ("[nobody]", "unknown process 'nobody'"),
    ("[bridge]", "itself"),
    ("[controller, controller]", "listed twice"),
    ("[controller]", "has no heartbeat"),
])
def test_lockstep_partners_are_checked(tmp_path: Path, value: str, words: str) -> None:
    text = GOOD.replace("    after: [controller]\n", f"    after: [controller]\n    lockstep_with: {value}\n")
    err = error_of(tmp_path, text)
    assert err.key is not None and err.key.startswith("processes.bridge.lockstep_with"), str(err)
    assert words in str(err)


def test_config_dir_is_where_relative_paths_and_the_placeholder_point(tmp_path: Path) -> None:
    """``load_launch(file, config_dir)`` (``up --config-dir``, the robot's agent): the channel table and
    ``{config_dir}`` are the given folder's, ``{launch_file}`` is the file itself."""
    from ballu_rt.supervisor.daemon import placeholders

    robot = tmp_path / "robot"
    robot.mkdir()
    (robot / "channels.yaml").write_text(CHANNELS)
    sent = tmp_path / "sent"
    sent.mkdir()
    path = sent / "launch.yaml"  # no channels.yaml next to it
    path.write_text(GOOD.replace('command: [sleep, "5"]',
                                 'command: [sleep, "{config_dir}", "{launch_file}"]'))
    with pytest.raises(ConfigError, match="channel table not found"):
        load_launch(path)
    cfg = load_launch(path, robot)
    assert cfg.channels_path == (robot / "channels.yaml").resolve() and cfg.base_dir == robot.resolve()
    argv = cfg.process("bridge").argv(placeholders(cfg, "test", tmp_path / "run", "bridge"))
    assert argv == ["sleep", str(robot.resolve()), str(path.resolve())]
    with pytest.raises(ConfigError, match="does not exist"):
        load_launch(path, tmp_path / "nowhere")


def test_the_agents_socket_name_is_no_namespace(tmp_path: Path) -> None:
    err = error_of(tmp_path, GOOD.replace("namespace: test", "namespace: agent"))
    assert err.line == 1 and "reserved" in str(err)


ROBOT_SYNC = """\
namespace: rob
channels: channels.yaml
processes:
  poller: {module: json.tool, writes: [imu]}
  quiet: {command: [sleep, "5"], heartbeat: false}
  sync: {module: json.tool, heartbeat: false, reads: [imu]}
sync:
  role: {role}
  {address}
  key_file: k.key
  up: [imu]
  heartbeats: {beats}
"""


def _sync_file(tmp_path: Path, role: str, beats: str) -> Path:
    import shutil

    shutil.copy(Path(__file__).resolve().parents[2] / "config" / "channels.yaml", tmp_path / "channels.yaml")
    path = tmp_path / "launch.yaml"
    address = "listen: 127.0.0.1:7447" if role == "robot" else "connect: robot.local:7447"
    text = ROBOT_SYNC.replace("{role}", role).replace("{address}", address)
    path.write_text(text.replace("{beats}", beats))
    return path


def test_the_robots_heartbeats_are_mirrored_by_name(tmp_path: Path) -> None:
    """``sync.heartbeats``: on the robot, processes with a heartbeat (node_<name> goes up); on a workstation
    the bus gets robot_node_<name>, which its processes may read, written by the sync daemon."""
    cfg = load_launch(_sync_file(tmp_path, "robot", "[poller]"))
    assert cfg.sync is not None and cfg.sync.heartbeats == ("poller",)
    [beat] = [c for c in cfg.sync.channels if c.name == "node_poller"]
    assert beat.direction == "up" and beat.receiver_name == "robot_node_poller"
    for beats, words in (("[nobody]", "'nobody' is not a process of this file"),
                         ("[quiet]", "'quiet' has no heartbeat"), ("[Bad-Name]", "expected a process name"),
                         ("[poller, poller]", "listed twice"), ("poller", "expected a list")):
        with pytest.raises(ConfigError, match=words) as info:
            load_launch(_sync_file(tmp_path, "robot", beats))
        assert info.value.line >= 12, (beats, info.value)
    ws = load_launch(_sync_file(tmp_path, "workstation", "[poller]").parent / "launch.yaml")
    assert "robot_node_poller" in ws.bus_table().channels()
    text = _sync_file(tmp_path, "workstation", "[poller]").read_text().replace(
        "  sync: {module: json.tool, heartbeat: false, reads: [imu]}",
        "  sync: {module: json.tool, heartbeat: false, writes: [imu]}\n"
        "  logger: {module: json.tool, heartbeat: false, reads: [imu, robot_node_poller]}")
    (tmp_path / "launch.yaml").write_text(text.replace("  poller: {module: json.tool, writes: [imu]}\n", ""))
    assert load_launch(tmp_path / "launch.yaml").process("logger").reads["robot_node_poller"] == \
        "robot_node_poller"


@pytest.mark.parametrize("name", ["offboard-workstation.yaml", "hil-offboard-workstation.yaml"])
def test_a_workstation_file_with_the_robots_heartbeats_passes_the_check(name: str) -> None:
    """``up --check``'s node checks see the bus the supervisor will make (robot_node_<name> included)."""
    from ballu_rt.supervisor.daemon import preflight

    cfg = load_launch(Path(__file__).resolve().parents[2] / "config" / name)
    assert cfg.sync is not None and cfg.sync.heartbeats
    problems = preflight(cfg, cfg.namespace)
    assert all(v is None for v in problems.values()), problems
