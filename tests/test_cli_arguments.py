"""The command lines of every `ballu-rt` subcommand, every node and every benchmark.

- One dialect: the options of one concept (``ballu_rt.config.cli_options``: -n/--namespace, --robot, --set,
  --duration, --settle-s, -o/--out, --seed, --seeds, -q/--quiet, --version) have the same flags, destination,
  type and help wording wherever they appear, each command has exactly the ones of its table below, no old
  spelling is visible in a --help, and every old spelling still parses, to the same values, with a note.
- Every numeric option refuses a negative, zero or non-finite value where it makes no sense: argparse's
  one-line error naming the option, exit status 2, before anything runs."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import pytest

from ballu_rt.cli import build_parser
from ballu_rt.config import cli_options
from ballu_rt.config.cli_types import non_negative_float, positive_float, seed

REPO = Path(__file__).resolve().parents[1]

#: (argv before the option, option, bad values, words of the message)
CLI_CASES = [
    (["bus", "hz", "ch"], "--duration", ["-1", "0", "nan", "inf"], "must be"),
    (["bus", "echo", "ch"], "--duration", ["-1", "nan"], "must be"),
    (["bus", "hz", "ch"], "--count", ["-1", "0", "2.5"], "integer"),
    (["bus", "echo", "ch"], "--count", ["-1", "0"], "must be an integer >= 1"),
    (["bus", "hz", "ch"], "--window", ["0", "1", "-3"], "must be an integer >= 2"),
    (["bus", "hz", "ch"], "--every", ["0", "-1", "nan"], "must be"),
    (["bus", "create", "ns"], "--mode", ["9", "77777", "rw"], "octal"),
    (["up", "sim"], "--duration", ["-1", "0", "inf"], "must be"),
    (["stop"], "--timeout", ["-1", "0", "nan"], "must be"),
    (["logs", "ctrl"], "--tail", ["-1"], "must be an integer >= 0"),
    (["eval", "--out", "x"], "--duration", ["0", "-5", "nan"], "must be"),
    (["eval", "--out", "x"], "--seeds", ["-1"], "must be an integer >= 0"),
    (["eval", "--out", "x"], "--speed-trim-gain", ["-0.5", "nan"], "must be"),
    (["eval", "--out", "x"], "--workers", ["0", "-2"], "must be an integer >= 1"),
    (["learn", "run", "--out", "x"], "--episodes", ["0", "-1"], "must be an integer >= 1"),
    (["learn", "run", "--out", "x"], "--episode-s", ["0", "nan"], "must be"),
    (["learn", "run", "--out", "x"], "--walk-check-s", ["-1", "inf"], "must be"),
    (["learn", "collect", "--out", "x"], "--seed", ["-1"], "must be an integer >= 0"),
    (["learn", "collect", "--out", "x"], "--workers", ["0"], "must be an integer >= 1"),
    (["model", "check", "ballu2"], "--preload-deg", ["nan", "inf"], "finite"),
    (["sim", "walk", "--out", "x"], "--duration", ["-1", "0", "nan"], "must be"),
    (["sim", "walk", "--out", "x"], "--seed", ["-1"], "must be an integer >= 0"),
    (["sim", "walk", "--out", "x"], "--fps", ["0", "-1"], "must be an integer >= 1"),
    (["sim", "sweep", "--out", "x"], "--duration", ["0", "nan"], "must be"),
    (["sim", "sweep", "--out", "x"], "--seeds", ["nominal,-1", "1,x", ","], "seeds"),
    (["eval", "--out", "x"], "--seeds", ["nominal", "0,-1"], "seeds are integers >= 0"),
    (["sim", "walk", "--out", "x"], "--settle-s", ["-1", "nan"], "must be"),
    (["sim", "walk", "--out", "x"], "--speed", ["nan", "x"], "number"),
    (["sim", "walk", "--out", "x"], "--set", ["pelvis.mass_kg", "=3", "a="], "expected KEY=VALUE"),
]


@pytest.mark.parametrize(("head", "option", "bad", "words"),
                         [(h, o, b, w) for h, o, bads, w in CLI_CASES for b in bads],
                         ids=lambda v: " ".join(v) if isinstance(v, list) else str(v))
def test_cli_options_refuse_bad_numbers(capsys, head, option, bad, words) -> None:
    with pytest.raises(SystemExit) as exit_:  # parse only: were the value let through, nothing runs
        build_parser().parse_args([*head, f"{option}={bad}"])
    err = capsys.readouterr().err
    assert exit_.value.code == 2, err
    assert f"error: argument {option}:" in err and words in err, err
    assert "Traceback" not in err and len(err.strip().splitlines()[-1]) < 200


def test_good_values_still_parse() -> None:
    parser = build_parser()
    args = parser.parse_args(["bus", "hz", "ch", "--duration", "0.5", "--count", "3", "--window", "2",
                              "--every", "0.1"])
    assert (args.duration, args.count, args.window, args.every) == (0.5, 3, 2, 0.1)
    assert parser.parse_args(["bus", "create", "ns", "--mode", "0600"]).mode == 0o600
    assert parser.parse_args(["logs", "ctrl", "--tail", "0"]).tail == 0
    assert parser.parse_args(["sim", "sweep"]).seeds is None  # the study's default
    assert parser.parse_args(["sim", "sweep", "--seeds", "2,nominal"]).seeds == [2, None]
    assert parser.parse_args(["eval", "--out", "x"]).seeds == [0, 1, 2]
    assert parser.parse_args(["eval", "--out", "x", "--seeds", "3,4"]).seeds == [3, 4]
    assert parser.parse_args(["learn", "run", "--out", "x", "--walk-check-s", "0"]).walk_check_s == 0.0


def _node_classes() -> list[type]:
    from ballu_rt.nodes.controller import ControllerNode
    from ballu_rt.nodes.estimator import EstimatorNode
    from ballu_rt.nodes.logger import LoggerNode
    from ballu_rt.nodes.sim_bridge import SimBridgeNode
    from ballu_rt.nodes.teleop import TeleopNode

    return [ControllerNode, EstimatorNode, LoggerNode, SimBridgeNode, TeleopNode]


NODE_CASES = [
    ("ControllerNode", "--actuation-s", ["0", "-0.1", "nan"]),
    ("ControllerNode", "--rest-s", ["-1", "inf"]),
    ("ControllerNode", "--start-delay-s", ["-1", "nan"]),
    ("ControllerNode", "--teleop-timeout-s", ["0", "-1"]),
    ("ControllerNode", "--rate-hz", ["-1", "nan", "inf"]),
    ("LoggerNode", "--chunk-kb", ["0", "-64"]),
    ("LoggerNode", "--flush-interval-s", ["0", "nan"]),
    ("LoggerNode", "--rotate-mb", ["-1", "inf"]),
    ("LoggerNode", "--rotate-s", ["0", "-600"]),
    ("SimBridgeNode", "--seed", ["-1"]),
    ("SimBridgeNode", "--control-period-s", ["0", "nan"]),
    ("SimBridgeNode", "--real-time-factor", ["0", "-1", "inf"]),
    ("SimBridgeNode", "--partner-timeout-s", ["0", "-2"]),
    ("SimBridgeNode", "--duration", ["-1", "nan"]),
    ("SimBridgeNode", "--tof-every", ["0", "-3"]),
    ("TeleopNode", "--rate-hz", ["-20"]),
]


@pytest.mark.parametrize(("node", "option", "bad"), [(n, o, b) for n, o, bads in NODE_CASES for b in bads])
def test_node_options_refuse_bad_numbers(capsys, monkeypatch, node, option, bad) -> None:
    cls = next(c for c in _node_classes() if c.__name__ == node)
    monkeypatch.setattr(cls, "_run_process", classmethod(lambda c, args: 0))  # were it let through: no run
    with pytest.raises(SystemExit) as exit_:
        cls.main(["-n", "unused", f"{option}={bad}"])
    err = capsys.readouterr().err
    assert exit_.value.code == 2 and f"error: argument {option}:" in err, err


def test_a_rate_from_the_environment_is_checked_too(capsys, monkeypatch) -> None:
    from ballu_rt.nodes.teleop import TeleopNode

    monkeypatch.setenv("BALLU_RATE_HZ", "nan")
    monkeypatch.setattr(TeleopNode, "_run_process", classmethod(lambda c, args: 0))
    with pytest.raises(SystemExit) as exit_:
        TeleopNode.main(["-n", "unused"])
    assert exit_.value.code == 2 and "argument --rate-hz: must be a finite number, got 'nan'" in \
        capsys.readouterr().err


#: Numeric options defined outside cli/ and the nodes' add_arguments (control/policy.py's controller options,
#: shared by `sim walk` and the controller node): still plain floats, left to that module's owner.
NOT_YET: set[str] = set()


def _parsers(*, leaves_only: bool = False,
             benchmarks: bool = False) -> list[tuple[str, argparse.ArgumentParser]]:
    """Every `ballu-rt` (sub)parser (only those that run something with ``leaves_only``), every node's
    parser (caught as the node builds it) and, with ``benchmarks``, every benchmark's."""
    out: list[tuple[str, argparse.ArgumentParser]] = []

    def walk(name: str, parser: argparse.ArgumentParser) -> None:
        subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
        if not (leaves_only and subs):
            out.append((name, parser))
        for action in subs:
            for sub_name, sub in action.choices.items():
                walk(f"{name} {sub_name}", sub)

    walk("ballu-rt", build_parser())

    class Caught(Exception):
        pass

    def catch(self: argparse.ArgumentParser, *args: object, **kwargs: object) -> None:
        raise Caught(self)

    for cls in _node_classes():
        with pytest.MonkeyPatch.context() as mp:
            mp.setattr(argparse.ArgumentParser, "parse_args", catch)
            with pytest.raises(Caught) as caught:
                cls.main([])
        out.append((cls.__name__, caught.value.args[0]))
    if benchmarks:
        out += [(f"benchmarks/{rel}", _benchmark(rel).build_parser()) for rel in BENCHMARKS]
    return out


#: Every benchmark script with a command line (each has ``build_parser()``).
BENCHMARKS = ("bus/run.py", "sim/bench_sim.py", "learn/bench_learn.py", "learn/bench_selection.py",
              "supervisor/run.py", "estimation/run.py")


def _benchmark(rel: str) -> Any:
    import importlib.util
    import sys

    path = REPO / "benchmarks" / rel
    name = "bench_" + rel.replace("/", "_").removesuffix(".py")
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def test_no_numeric_option_is_a_plain_int_or_float() -> None:
    plain = [(name, a.option_strings[0]) for name, parser in _parsers(benchmarks=True)
             for a in parser._actions
             if a.type in (int, float) and a.option_strings and a.option_strings[0] not in NOT_YET]
    assert not plain, f"use ballu_rt.config.cli_types for: {plain}"


# -- one dialect ---------------------------------------------------------------------------------------------
#: Each shared concept: its flags, destination, type (None: a string or a flag) and the start of its help.
CONCEPTS: dict[str, tuple[tuple[str, ...], str, Any, str]] = {
    "namespace": (("-n", "--namespace"), "namespace", None, cli_options.HELP["namespace"]),
    "robot": (("--robot",), "robot", None, cli_options.HELP["robot"]),
    "set": (("--set",), "set", cli_options.key_value, cli_options.HELP["set"]),
    "duration": (("--duration",), "duration", positive_float, ""),
    "settle": (("--settle-s",), "settle_s", non_negative_float, cli_options.HELP["settle"]),
    "out": (("-o", "--out"), "out", Path, cli_options.HELP["out"] + " "),
    "seed": (("--seed",), "seed", seed, cli_options.HELP["seed"] + ": "),
    "seeds": (("--seeds",), "seeds", "seed_list", cli_options.HELP["seeds"]),
    "quiet": (("-q", "--quiet"), "quiet", None, cli_options.HELP["quiet"]),
    "version": (("--version",), "version", None, "show program's version number"),
    "host": (("--host",), "host", None, cli_options.HELP["host"]),
    "key": (("--key",), "key", Path, cli_options.HELP["key"]),
}
#: Spellings of these concepts that are no more (each still parses, hidden, with a deprecation note).
OLD = {"-b", "--bus", "--override", "--duration-s", "--starts", "--run-dir", "--plot", "--speed-m-per-s",
       "--seconds"}

#: Which shared options each command has: a command that works on a robot has --robot (and --set when it
#: builds one), one that writes files has --out, one that runs for a while --duration, ... and every one -q.
N, R, S, D, T, OUT, SD, SDS, Q, V, H, K = ("namespace", "robot", "set", "duration", "settle", "out", "seed",
                                           "seeds", "quiet", "version", "host", "key")
EXPECTED: dict[str, set[str]] = {
    "ballu-rt": {V},
    "ballu-rt bench bus": {OUT, Q}, "ballu-rt bench sync": {OUT, Q}, "ballu-rt bench camera": {OUT, Q},
    "ballu-rt bench estimation": {OUT, Q},
    "ballu-rt bus create": {N, Q}, "ballu-rt bus inspect": {N, Q}, "ballu-rt bus remove": {N, Q},
    "ballu-rt bus list": {N, Q}, "ballu-rt bus echo": {N, D, Q}, "ballu-rt bus hz": {N, D, Q},
    "ballu-rt eval": {OUT, R, S, D, T, SDS, Q},
    "ballu-rt learn run": {OUT, SD, R, T, Q}, "ballu-rt learn collect": {OUT, SD, R, Q},
    "ballu-rt learn select": {OUT, Q}, "ballu-rt learn inspect": {Q},
    "ballu-rt log info": {Q}, "ballu-rt log events": {Q}, "ballu-rt log plot": {OUT, Q},
    "ballu-rt log recover": {Q},
    "ballu-rt model check": {R, S, OUT, Q},
    "ballu-rt hw scan": {R, S, Q}, "ballu-rt hw probe": {R, S, Q}, "ballu-rt hw read": {R, S, Q},
    "ballu-rt sim walk": {D, T, OUT, R, SD, S, Q}, "ballu-rt sim sweep": {R, OUT, SDS, D, T, S, Q},
    "ballu-rt sim xml": {R, S, OUT, Q},
    "ballu-rt sync keygen": {OUT, Q}, "ballu-rt sync check-key": {Q}, "ballu-rt sync config": {N, OUT, Q},
    "ballu-rt up": {N, OUT, D, Q, H, K}, "ballu-rt status": {N, Q, H, K}, "ballu-rt stop": {N, Q, H, K},
    "ballu-rt restart": {N, Q, H, K}, "ballu-rt logs": {N, Q, H, K},
    "ballu-rt agent": {OUT, Q, K}, "ballu-rt attach": {N, OUT, D, Q, K},
    "ControllerNode": {N, Q, V, R}, "LoggerNode": {N, Q, V, OUT}, "SimBridgeNode": {N, Q, V, R, SD, S, D},
    "TeleopNode": {N, Q, V}, "EstimatorNode": {N, Q, V, R, S},
    "benchmarks/bus/run.py": {OUT, Q}, "benchmarks/sim/bench_sim.py": {OUT, D, Q},
    "benchmarks/learn/bench_learn.py": {OUT, Q}, "benchmarks/learn/bench_selection.py": {OUT, Q},
    "benchmarks/supervisor/run.py": {OUT, Q}, "benchmarks/estimation/run.py": {OUT, Q},
}


def _visible(parser: argparse.ArgumentParser) -> list[argparse.Action]:
    return [a for a in parser._actions if a.help is not argparse.SUPPRESS and a.option_strings]


def _concept_of(action: argparse.Action) -> str | None:
    for concept, (flags, dest, _, _) in CONCEPTS.items():
        if set(action.option_strings) & set(flags) or action.dest == dest:
            return concept
    return None


def test_every_command_is_in_the_table() -> None:
    names = {name for name, _ in _parsers(leaves_only=True, benchmarks=True)} | {"ballu-rt"}
    assert names == set(EXPECTED), f"new: {names - set(EXPECTED)}, gone: {set(EXPECTED) - names}"


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_shared_options_are_spelled_the_same_everywhere(name: str) -> None:
    parser = dict([*_parsers(leaves_only=True, benchmarks=True), ("ballu-rt", build_parser())])[name]
    found: dict[str, argparse.Action] = {}
    for action in _visible(parser):
        concept = _concept_of(action)
        if concept is None:
            continue
        flags, dest, type_, help_ = CONCEPTS[concept]
        assert tuple(action.option_strings) == flags, (name, action.option_strings, "should be", flags)
        assert action.dest == dest, (name, flags, action.dest)
        kind = getattr(action.type, "__name__", action.type) if type_ == "seed_list" else action.type
        assert kind in (("seed_list", "seed_list_nominal") if type_ == "seed_list" else (type_,)), \
            (name, flags, action.type)
        assert (action.help or "").startswith(help_), (name, flags, action.help, "should start", help_)
        found[concept] = action
    assert set(found) == EXPECTED[name], f"{name}: has {sorted(found)}, the table: {sorted(EXPECTED[name])}"
    if "duration" in found:  # the unit, in words: the option has no suffix
        assert "in seconds" in found["duration"].help, (name, found["duration"].help)
    old = [s for a in _visible(parser) for s in a.option_strings if s in OLD]
    assert not old, f"{name} shows old spellings {old} in its --help"


def test_the_speed_options_say_their_unit() -> None:
    walk = dict(_parsers(leaves_only=True))["ballu-rt sim walk"]
    helps = {a.dest: a.help for a in _visible(walk)}
    assert "in m/s" in helps["speed"] and "m/s" in helps["start_speed"]


#: (old argv, new argv): the old spelling parses to the same values, with a note naming the new one.
ALIASES = [
    (["bus", "list", "sim"], ["bus", "list", "-n", "sim"], "use --namespace sim"),
    (["bus", "create", "--bus", "sim"], ["bus", "create", "-n", "sim"], "--bus is deprecated"),
    (["bus", "echo", "imu", "-b", "sim"], ["bus", "echo", "imu", "-n", "sim"], "-b is deprecated"),
    (["model", "check", "ballu3"], ["model", "check", "--robot", "ballu3"], "use --robot ballu3"),
    (["model", "check", "--plot", "k.png"], ["model", "check", "--out", "k.png"], "--plot is deprecated"),
    (["sim", "sweep", "--starts", "nominal,2"], ["sim", "sweep", "--seeds", "nominal,2"], "--starts"),
    (["eval", "-o", "x", "--seeds", "0", "1"], ["eval", "-o", "x", "--seeds", "0,1"], "space-separated"),
    (["sim", "walk", "-o", "x", "--speed-m-per-s", "0.1"], ["sim", "walk", "-o", "x", "--speed", "0.1"],
     "--speed-m-per-s is deprecated"),
    (["bench", "bus", "--json", "b.json"], ["bench", "bus", "--out", "b.json"], "--json is deprecated"),
    (["up", "sim", "--run-dir", "r"], ["up", "sim", "--out", "r"], "--run-dir is deprecated"),
]


@pytest.mark.parametrize(("old", "new", "words"), ALIASES, ids=lambda v: " ".join(v) if isinstance(v, list)
                         else None)
def test_old_spellings_still_work_with_a_note(capsys, old, new, words) -> None:
    new_args = vars(build_parser().parse_args(new))
    assert "deprecated" not in capsys.readouterr().err
    old_args = {k: v for k, v in vars(build_parser().parse_args(old)).items() if not k.startswith("_")}
    err = capsys.readouterr().err
    assert {k: v for k, v in new_args.items() if not k.startswith("_")} == old_args
    assert "note:" in err and "deprecated" in err and words in err and len(err.strip().splitlines()) == 1, err


@pytest.mark.parametrize(("node", "old", "new"), [
    ("SimBridgeNode", ["--bus", "x", "--override", "pelvis.mass_kg=+1%", "--duration-s", "3"],
     ["-n", "x", "--set", "pelvis.mass_kg=+1%", "--duration", "3"]),
    ("ControllerNode", ["--bus", "x", "--speed-m-per-s", "0.1"], ["-n", "x", "--speed", "0.1"]),
])
def test_old_node_spellings_still_work_with_a_note(capsys, monkeypatch, node, old, new) -> None:
    cls = next(c for c in _node_classes() if c.__name__ == node)
    seen: list[argparse.Namespace] = []
    monkeypatch.setattr(cls, "_run_process", classmethod(lambda c, args: seen.append(args) or 0))
    assert cls.main(new) == 0 and cls.main(old) == 0
    assert vars(seen[0]) == vars(seen[1])
    assert capsys.readouterr().err.count("deprecated") == len(old) // 2


def test_version(capsys) -> None:
    import ballu_rt
    from ballu_rt.nodes.teleop import TeleopNode

    with pytest.raises(SystemExit) as exit_:
        build_parser().parse_args(["--version"])
    assert exit_.value.code == 0 and capsys.readouterr().out.strip() == f"ballu-rt {ballu_rt.__version__}"
    with pytest.raises(SystemExit):
        TeleopNode.main(["--version"])
    assert capsys.readouterr().out.strip() == f"ballu-rt {ballu_rt.__version__}"


def test_namespace_defaults_to_ballu_bus(monkeypatch) -> None:
    monkeypatch.setenv("BALLU_BUS", "fromenv")
    parser = build_parser()
    for argv in (["bus", "list"], ["bus", "echo", "imu"], ["status"], ["logs", "x"]):
        assert parser.parse_args(argv).namespace == "fromenv", argv
    assert parser.parse_args(["up", "sim"]).namespace is None  # up: the launch file's namespace
    monkeypatch.delenv("BALLU_BUS")
    assert build_parser().parse_args(["bus", "list"]).namespace is None


def test_sweep_help_states_the_studys_default_starts() -> None:
    from ballu_rt.cli.sim import SWEEP_STARTS_TEXT
    from ballu_rt.config.cli_options import NOMINAL
    from ballu_rt.sim.study import DEFAULT_STARTS

    assert ",".join(NOMINAL if s is None else str(s) for s in DEFAULT_STARTS) == SWEEP_STARTS_TEXT
