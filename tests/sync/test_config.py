"""The ``sync:`` configuration (ballu_rt.sync.config): the example parses to what the daemon needs, every
mistake is a ConfigError at its file, line and key, in a sync file and in a launch file (``up --check``), and
no document — of the right shape or not — gets anything but a located ConfigError."""

from __future__ import annotations

import json
import tempfile
import textwrap
from pathlib import Path

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ballu_rt.bus import ChannelTable
from ballu_rt.cli import main
from ballu_rt.config import parse_yaml
from ballu_rt.errors import ConfigError
from ballu_rt.supervisor.config import load_launch
from ballu_rt.sync.config import DAEMON_JSON_VERSION, load_sync, parse_address, parse_sync

REPO = Path(__file__).resolve().parents[2]
CHANNELS = REPO / "config" / "channels.yaml"
TABLE = ChannelTable.load(CHANNELS)

EXAMPLE = """\
sync:
  role: robot            # robot (listens) | workstation (connects)
  listen: 0.0.0.0:7447   # robot side
  connect: robot.local:7447   # workstation side
  key_file: /etc/ballu-rt/sync.key
  up: [imu, tof, joint_enc, servo_cmd, state, events, sensor_health]    # robot -> workstation
  down: [knee_cmd, teleop]                                               # workstation -> robot
  heartbeat_s: 0.2
  reconnect: {backoff_s: 0.2, backoff_max_s: 5.0}
"""


def write(tmp_path: Path, text: str, name: str = "sync.yaml") -> Path:
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


def test_the_example_parses_to_the_daemons_json(tmp_path: Path) -> None:
    cfg = load_sync(write(tmp_path, EXAMPLE))
    assert cfg.role == "robot" and cfg.address == ("0.0.0.0", 7447) and cfg.connect == ("robot.local", 7447)
    assert cfg.up == ("imu", "tof", "joint_enc", "servo_cmd", "state", "events", "sensor_health")
    assert cfg.down == ("knee_cmd", "teleop") and cfg.sends == cfg.up and cfg.receives == cfg.down
    assert (cfg.heartbeat_s, cfg.backoff_s, cfg.backoff_max_s) == (0.2, 0.2, 5.0)
    out = json.loads(cfg.to_daemon_json("robot"))
    assert out["version"] == DAEMON_JSON_VERSION and out["namespace"] == "robot"
    assert (out["role"], out["mode"], out["address"], out["port"]) == ("robot", "listen", "0.0.0.0", 7447)
    assert out["key_file"] == "/etc/ballu-rt/sync.key"
    imu = out["channels"][0]
    info = TABLE.channel("imu")
    assert imu["name"] == "imu" and imu["direction"] == "up" and imu["action"] == "send"
    assert (imu["kind"], imu["capacity"], imu["record_size"]) == ("stream", info.capacity, info.record_size)
    assert [f["name"] for f in imu["fields"]] == [f.name for f in info.fields]
    knee = next(c for c in out["channels"] if c["name"] == "knee_cmd")
    assert (knee["kind"], knee["action"]) == ("latest", "receive")
    assert out["limits"]["peer_timeout_s"] > out["limits"]["heartbeat_s"]
    assert out["limits"]["max_record_bytes"] == max(TABLE.channel(c).record_size for c in cfg.up + cfg.down)
    assert out["source"] == {"path": str(tmp_path / "sync.yaml"), "line": 1}


def test_the_workstation_connects_and_sends_down(tmp_path: Path) -> None:
    cfg = load_sync(write(tmp_path, """\
        sync:
          role: workstation
          connect: "[fe80::1]:7447"
          key_file: keys/sync.key
          up: [state]
          down: [knee_cmd]
        """))
    assert cfg.address == ("fe80::1", 7447) and cfg.listen is None
    assert cfg.key_file == tmp_path / "keys" / "sync.key"  # relative: to the file
    out = cfg.to_daemon_dict()
    assert out["mode"] == "connect" and out["namespace"] is None
    assert [(c["name"], c["action"]) for c in out["channels"]] == [("state", "receive"), ("knee_cmd", "send")]
    assert (cfg.heartbeat_s, cfg.backoff_s, cfg.backoff_max_s) == (0.2, 0.2, 5.0)  # the defaults
    assert "connects to [fe80::1]:7447" in cfg.summary()


#: (changes to the good section, the key named, the line, words of the message); an error about the section
#: as a whole is at its first line (2)
GOOD = {"role": "robot", "listen": "0.0.0.0:7447", "key_file": "/k", "up": "[imu]", "down": "[knee_cmd]"}
ERRORS = [
    ({"colour": "red"}, "sync.colour", 7, "unknown key"),
    ({"up": "[imu, gps]"}, "sync.up[1]", 5, "no channel named 'gps'"),
    ({"up": "[imu, imu]"}, "sync.up[1]", 5, "listed twice"),
    ({"up": "imu"}, "sync.up", 5, "expected a list"),
    ({"down": "[knee_cmd, imu]"}, "sync.down[1]", 6, "in up too (line 5)"),
    ({"listen": "robot.local:7447"}, "sync.listen", 3, "an IP address to bind"),
    ({"listen": "0.0.0.0"}, "sync.listen", 3, "expected HOST:PORT"),
    ({"listen": "0.0.0.0:70000"}, "sync.listen", 3, "port must be a number in 0..65535"),
    ({"listen": "::1:7447"}, "sync.listen", 3, "in brackets"),
    ({"listen": 7447}, "sync.listen", 3, "expected str"),
    ({"listen": None}, "sync", 2, "missing required key 'sync.listen'"),
    ({"role": "workstation"}, "sync", 2, "missing required key 'sync.connect'"),
    ({"role": "workstation", "connect": "bad_host!:1"}, "sync.connect", 7, "not a host name"),
    ({"role": "workstation", "connect": "robot.local:0"}, "sync.connect", 7, "1..65535"),
    ({"key_file": None}, "sync", 2, "missing required key 'sync.key_file'"),
    ({"key_file": '""'}, "sync.key_file", 4, "must not be empty"),
    ({"key_file": "~nosuchuser0x/sync.key"}, "sync.key_file", 4, "cannot expand '~nosuchuser0x'"),
    ({"role": "both"}, "sync.role", 2, "unknown role 'both'"),
    ({"up": "[]", "down": "[]"}, "sync", 2, "nothing to mirror"),
    ({"heartbeat_s": "-1"}, "sync.heartbeat_s", 7, "> 0"),
    ({"heartbeat_s": ".nan"}, "sync.heartbeat_s", 7, "finite"),
    ({"heartbeat_s": "60"}, "sync.heartbeat_s", 7, "<= 10"),
    ({"reconnect": "{backoff_s: 2, backoff_max_s: 1}"}, "sync.reconnect.backoff_max_s", 7, "must be >="),
    ({"reconnect": "{backof_s: 2}"}, "sync.reconnect.backof_s", 7, "unknown key"),
    ({"reconnect": "fast"}, "sync.reconnect", 7, "expected a mapping"),
]


def section(changes: dict[str, object]) -> str:
    values = {**GOOD, **changes}
    lines = ["sync:"]
    for key, value in values.items():
        if value is not None:
            lines.append(f"  {key}: {value}")
    return "\n".join(lines) + "\n"


@pytest.mark.parametrize(("changes", "key", "line", "words"), ERRORS, ids=[e[3] for e in ERRORS])
def test_every_mistake_is_located(tmp_path: Path, changes, key, line, words) -> None:
    path = write(tmp_path, section(changes))
    with pytest.raises(ConfigError) as err:
        load_sync(path)
    assert (err.value.path, err.value.key) == (str(path), key), str(err.value)
    assert err.value.line == line and words in err.value.reason, str(err.value)


def test_a_sync_file_needs_its_section_and_may_name_its_table(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="missing required key 'sync'"):
        load_sync(write(tmp_path, "channels: channels.yaml\n"))
    with pytest.raises(ConfigError, match="unknown key"):
        load_sync(write(tmp_path, section({}) + "extra: 1\n"))
    (tmp_path / "channels.yaml").write_text("channels:\n  only: {kind: latest, fields: {x: int64}}\n")
    with pytest.raises(ConfigError, match=r"no channel named 'imu'.*only"):
        load_sync(write(tmp_path, "channels: channels.yaml\n" + section({})))
    cfg = load_sync(write(tmp_path, "channels: channels.yaml\n" + section({"up": "[only]", "down": "[]"})))
    assert cfg.up == ("only",)


def launch_file(tmp_path: Path, sync_text: str) -> Path:
    return write(tmp_path, f"""\
namespace: synctest
channels: {CHANNELS}
external_writers: [knee_cmd]
processes:
  idle:
    command: [sleep, "1"]
    heartbeat: false
{sync_text}""", "launch.yaml")


def test_a_launch_file_carries_a_sync_section(tmp_path: Path) -> None:
    cfg = load_launch(launch_file(tmp_path, section({})))
    assert cfg.sync is not None and cfg.sync.namespace == "synctest" and cfg.sync.up == ("imu",)
    assert json.loads(cfg.sync.to_daemon_json())["namespace"] == "synctest"
    assert load_launch(launch_file(tmp_path, "")).sync is None
    path = launch_file(tmp_path, section({"up": "[imu, gps]"}))
    with pytest.raises(ConfigError) as err:
        load_launch(path)
    assert (err.value.path, err.value.line, err.value.key) == (str(path), 12, "sync.up[1]")
    # load_sync reads the same section from the launch file, with its channel table and namespace
    assert load_sync(launch_file(tmp_path, section({}))).namespace == "synctest"


def test_a_launch_file_without_channels_cannot_sync(tmp_path: Path) -> None:
    path = write(tmp_path, "namespace: x\nprocesses:\n  p: {command: [sleep, '1'], heartbeat: false}\n"
                 + section({}), "launch.yaml")
    with pytest.raises(ConfigError, match="sync needs a channel table") as err:
        load_launch(path)
    assert err.value.key == "sync" and err.value.line == 4


def test_up_check_checks_the_sync_section(tmp_path: Path, capsys) -> None:
    assert main(["up", str(launch_file(tmp_path, section({}))), "--check"]) == 0
    out = capsys.readouterr().out
    assert "sync: robot, listens on 0.0.0.0:7447, key /k; sends imu; receives knee_cmd" in out, out
    assert main(["up", str(launch_file(tmp_path, section({"down": "[imu]"}))), "--check"]) == 2
    err = capsys.readouterr().err
    assert "launch.yaml:13: sync.down[0]: channel 'imu' is in up too" in err, err


def test_sync_config_prints_the_json(tmp_path: Path, capsys) -> None:
    path = launch_file(tmp_path, section({}))
    assert main(["sync", "config", str(path)]) == 0
    assert json.loads(capsys.readouterr().out)["namespace"] == "synctest"
    out = tmp_path / "daemon.json"
    assert main(["sync", "config", str(path), "-n", "other", "--out", str(out), "-q"]) == 0
    assert json.loads(out.read_text())["namespace"] == "other" and capsys.readouterr().err == ""


@pytest.mark.parametrize(("text", "bind", "expected"), [
    ("0.0.0.0:7447", True, ("0.0.0.0", 7447)), ("[::]:0", True, ("::", 0)),
    ("robot.local:7447", False, ("robot.local", 7447)), ("10.0.0.2:1", False, ("10.0.0.2", 1)),
    ("[::1]:65535", False, ("::1", 65535)),
])
def test_good_addresses(text: str, bind: bool, expected: tuple[str, int]) -> None:
    assert parse_address(text, bind=bind) == expected


@pytest.mark.parametrize("text", ["", ":7447", "host:", "host:-1", "host:１２", "[::1:7447", "[1.2.3.4]:1",
                                  "a..b:1", "-a.b:1", "1.2.3.999:1", "host:123456"])
def test_bad_addresses(text: str) -> None:
    with pytest.raises(ValueError):
        parse_address(text, bind=False)


# -- renamed channels ({FROM: TO}: the sender's FROM into the receiver's TO) --------------------------------
def table_with_robot_events(tmp_path: Path) -> Path:
    """The project's channel table plus robot_events (events' schema) and a look-alike of another schema."""
    doc = yaml.safe_load(CHANNELS.read_text())
    chans = doc.get("channels", doc)
    chans["robot_events"] = dict(chans["events"])
    chans["robot_events_small"] = {**chans["events"], "capacity": 16}
    path = tmp_path / "channels.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def test_a_renamed_channel_goes_to_the_daemon_both_ways(tmp_path: Path) -> None:
    table_with_robot_events(tmp_path)
    text = """\
        channels: channels.yaml
        sync:
          role: ROLE
          listen: 0.0.0.0:7447
          connect: robot.local:7447
          key_file: /k
          up: [imu, {events: robot_events}]
          down: [knee_cmd]
        """
    robot = load_sync(write(tmp_path, text.replace("ROLE", "robot")))
    ws = load_sync(write(tmp_path, text.replace("ROLE", "workstation"), "ws.yaml"))
    assert robot.up == ("imu", "events") and robot.sends == ("imu", "events")
    assert ws.receives == ("imu", "events") and ws.recv_args() == ("imu", "events=robot_events")
    assert robot.recv_args() == ("knee_cmd",)
    out = {c["name"]: c for c in ws.to_daemon_dict()["channels"]}
    assert (out["events"]["action"], out["events"]["local"]) == ("receive", "robot_events")
    assert out["imu"]["local"] == "imu"
    sent = {c["name"]: c for c in robot.to_daemon_dict()["channels"]}
    assert sent["events"]["local"] == "events"  # the sender reads its own events
    assert "events as robot_events" in ws.summary()
    from ballu_rt.nodes.syncd import daemon_args

    args = daemon_args(str(tmp_path / "ws.yaml"))
    assert args[args.index("--recv") + 1] == "imu,events=robot_events"
    args = daemon_args(str(tmp_path / "sync.yaml"))
    assert args[args.index("--send") + 1] == "imu,events"


@pytest.mark.parametrize(("up", "key", "words"), [
    ("[{events: robot_events_small}]", "sync.up[0].events", "holds 256 records, 'robot_events_small' 16"),
    ("[{events: knee_cmd}]", "sync.up[0].events", "is a stream channel, 'knee_cmd' a latest one"),
    ("[{events: gps}]", "sync.up[0].events", "no channel named 'gps'"),
    ("[{events: robot_events, imu: imu}]", "sync.up[0]", "one mapping {SENDER_NAME: RECEIVER_NAME}"),
    ("[{events: robot_events}, robot_events]", "sync.up[1]", "'robot_events' receives two channels"),
    ("[events, {events: robot_events}]", "sync.up[1]", "listed twice"),
])
def test_a_bad_rename_is_located(tmp_path: Path, up: str, key: str, words: str) -> None:
    table_with_robot_events(tmp_path)
    path = write(tmp_path, f"""\
        channels: channels.yaml
        sync:
          role: robot
          listen: 0.0.0.0:7447
          key_file: /k
          up: {up}
        """)
    with pytest.raises(ConfigError) as err:
        load_sync(path)
    assert err.value.path == str(path) and err.value.line == 6, str(err.value)
    assert key in str(err.value) and words in str(err.value), str(err.value)


def test_a_rename_onto_a_channel_the_host_sends_is_refused(tmp_path: Path) -> None:
    table_with_robot_events(tmp_path)
    path = write(tmp_path, """\
        channels: channels.yaml
        sync:
          role: workstation
          connect: robot.local:7447
          key_file: /k
          up: [{events: robot_events}]
          down: [robot_events]
        """)
    with pytest.raises(ConfigError, match="sent by the workstation and would be written"):
        load_sync(path)


# -- fuzz ----------------------------------------------------------------------------------------------------
NAMES = sorted(TABLE.channels())
scalars = st.one_of(st.none(), st.booleans(), st.integers(), st.floats(), st.text(max_size=20))
anything = st.recursive(scalars, lambda inner: st.one_of(
    st.lists(inner, max_size=4), st.dictionaries(st.one_of(st.text(max_size=8), st.integers()), inner,
                                                 max_size=4)), max_leaves=12)
addresses = st.one_of(st.sampled_from(["0.0.0.0:7447", "robot.local:7447", "[::1]:1", "x:0", "1.2.3.4",
                                       ":1", "[::1]", "a_b:3"]), st.text(max_size=20), scalars)
renames = st.dictionaries(st.one_of(st.sampled_from([*NAMES, "gps"]), scalars),
                          st.one_of(st.sampled_from([*NAMES, "gps"]), scalars), max_size=2)
channel_lists = st.one_of(st.lists(st.one_of(st.sampled_from([*NAMES, "gps"]), renames, scalars), max_size=5),
                          anything)
right_shape = st.fixed_dictionaries({}, optional={
    "role": st.one_of(st.sampled_from(["robot", "workstation", "both"]), scalars),
    "listen": addresses, "connect": addresses,
    "key_file": st.one_of(st.sampled_from(["/etc/ballu-rt/sync.key", "k.key", "~/k", "~nobody0x/k", ""]),
                          scalars),
    "up": channel_lists, "down": channel_lists,
    "heartbeat_s": st.one_of(st.floats(), st.integers(), scalars),
    "reconnect": st.one_of(st.fixed_dictionaries({}, optional={
        "backoff_s": st.one_of(st.floats(), st.integers()), "backoff_max_s": st.one_of(st.floats(), scalars),
        "jitter": scalars}), anything),
    "colour": scalars,
})


def check_located(document: object) -> None:
    """Parse ``document`` (dumped as YAML) as a sync file: a SyncConfig, or a ConfigError with a location."""
    text = yaml.safe_dump(document, allow_unicode=True)
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "sync.yaml"
        path.write_text(text)
        try:
            load_sync(path, table=TABLE)
        except ConfigError as err:
            assert err.path == str(path) and err.line is not None, (str(err), text)
        try:
            doc = parse_yaml(text, "fuzz.yaml")
        except ConfigError as err:  # e.g. a mapping key YAML allows and a config does not (null)
            assert err.path == "fuzz.yaml" and err.line is not None, (str(err), text)
            return
        if hasattr(doc, "key_lines") and "sync" in doc:  # and as a launch file's section
            try:
                parse_sync(doc["sync"], doc, "sync", TABLE, folder)
            except ConfigError as err:
                assert err.path == "fuzz.yaml" and err.line is not None, (str(err), text)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(right_shape)
def test_fuzz_documents_of_the_right_shape(sync: dict[str, object]) -> None:
    check_located({"sync": sync})


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.one_of(anything, st.dictionaries(st.sampled_from(["sync", "channels", "other"]), anything,
                                           max_size=3)))
def test_fuzz_documents_of_the_wrong_shape(document: object) -> None:
    check_located(document)
