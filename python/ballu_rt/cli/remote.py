"""`ballu-rt agent` (on the robot) and `ballu-rt attach HOST` (on the workstation).

    ballu-rt agent                           # the robot's standing agent: --host commands reach it
    ballu-rt attach ballu3.local             # the workstation side of the robot's running sync link:
                                             # a mirrored namespace and the logger, in one command
    ballu-rt attach ballu3.local --config offboard-workstation.yaml   # ... or this launch file's

`attach` asks the robot's agent which launch file runs there with a ``sync:`` section (robot role), and runs
on this machine the other half: the sync daemon connecting to the robot's data port, receiving every channel
the robot sends up and sending every channel it receives, and the logger recording what arrives. The
generated launch file is kept in the run folder (``attach.yaml``: run it again with ``ballu-rt up``). With
``--config FILE`` it runs FILE instead, its ``sync.connect`` pointed at HOST.
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import os
import sys
from pathlib import Path
from typing import Any

from ballu_rt.config.cli_options import add_duration, add_key, add_namespace, add_out, add_quiet
from ballu_rt.errors import BalluError

SYNC_MODULE = "ballu_rt.nodes.syncd"


def register(sub: argparse._SubParsersAction) -> None:
    text = ("the robot's agent: serves `ballu-rt status|up|stop|restart|logs --host` from workstations, "
            "through ballu-syncd with the link's key")
    p = sub.add_parser("agent", help=text, description=text + ". Runs until SIGTERM/Ctrl-C; stops the "
                                                              "supervisors it started when it stops.")
    p.add_argument("--listen", metavar="HOST:PORT", default=None,
                   help="where its ballu-syncd listens (default 0.0.0.0:7448: every interface)")
    p.add_argument("--local-only", action="store_true",
                   help="no ballu-syncd: only the local socket <runtime dir>/agent.sock")
    add_key(p)
    p.add_argument("--config-dir", metavar="DIR", type=Path,
                   help="the robot's configuration folder a sent launch file is checked and run against "
                        "(default: the one that holds channels.yaml in the configuration search path)")
    add_out(p, "the launch files sent to it, and their runs, into DIR (default: $STATE_DIRECTORY/agent, "
               "else ~/.local/state/ballu-rt/agent)", kind="DIR")
    add_quiet(p)
    p.set_defaults(func=_agent)

    text = "the workstation side of a robot's sync link: a mirrored namespace and the logger, in one command"
    p = sub.add_parser("attach", help=text,
                       description=text + ". " + __doc__.split("\n\n")[2].replace("\n", " "))
    p.add_argument("robot", metavar="HOST[:PORT]",
                   help="the robot: a host name or an IP address, and its agent's port (default 7448); the "
                        "data link's port is the one the robot's sync: section listens on")
    add_namespace(p, "the launch file's; generated: <the robot's namespace>_ws", env=False)
    p.add_argument("--config", metavar="FILE",
                   help="run this workstation launch file (with a sync: section, role workstation) instead "
                        "of the generated one; its sync.connect is pointed at HOST")
    add_key(p)
    add_out(p, "this run's logs into DIR (default: a new out/attach/<namespace>/<timestamp>)", kind="DIR")
    add_duration(p, None, "stop after this much wall time", default_text="default: run until stopped", old=())
    add_quiet(p)
    p.set_defaults(func=_attach)


# --- agent --------------------------------------------------------------------------------------------------
def _agent(args: argparse.Namespace) -> int:
    from ballu_rt.config.paths import find_config_file
    from ballu_rt.supervisor.agent import Agent, AgentProcess, agent_socket_path
    from ballu_rt.sync import AGENT_PORT
    from ballu_rt.sync.config import parse_address

    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("%(asctime)s agent: %(message)s", "%H:%M:%S"))
    logger = logging.getLogger("ballu_rt.supervisor.agent")
    logger.handlers[:] = [handler]
    logger.setLevel(logging.WARNING if args.quiet else logging.INFO)
    logger.propagate = False
    listen = None
    if not args.local_only:
        listen = args.listen or f"0.0.0.0:{AGENT_PORT}"
        try:
            parse_address(listen, bind=True)
        except ValueError as err:
            raise BalluError(f"--listen {listen}: {err}") from None
    config_dir = (args.config_dir or find_config_file("channels.yaml", "channel table").parent).resolve()
    if args.out is not None:
        state = args.out
    elif os.environ.get("STATE_DIRECTORY"):
        state = Path(os.environ["STATE_DIRECTORY"].split(":")[0]) / "agent"
    else:
        state = Path.home() / ".local" / "state" / "ballu-rt" / "agent"
    agent = Agent(config_dir=config_dir, launch_dir=state / "launch")
    return AgentProcess(agent, agent_socket_path(), listen, args.key,
                        syncd_args=("-q",) if args.quiet else ()).run()


# --- attach -------------------------------------------------------------------------------------------------
def _attach(args: argparse.Namespace) -> int:
    from ballu_rt.cli.supervisor import _setup_logging
    from ballu_rt.config.paths import resolve_config_path
    from ballu_rt.supervisor.config import load_launch
    from ballu_rt.supervisor.daemon import Supervisor
    from ballu_rt.supervisor.remote import parse_host
    from ballu_rt.sync.config import format_address

    host, _ = parse_host(args.robot, 1)
    if args.config:
        cfg = load_launch(resolve_config_path(args.config, ".yaml", "launch file"))
        if cfg.sync is None or cfg.sync.role != "workstation":
            raise BalluError(f"{cfg.path}: attach runs a workstation launch file: it needs a sync: section "
                             "with role: workstation")
        _, port = cfg.sync.address
        cfg = point_at(cfg, host, port)
    else:
        section, robot_ns = robot_sync_section(args)
        namespace = args.namespace or f"{robot_ns}_ws"
        text = workstation_launch(section, host, namespace, args.key)
        gen_dir = Path(args.out) if args.out is not None else Path("out") / "attach" / namespace
        gen_dir.mkdir(parents=True, exist_ok=True)
        path = gen_dir / "attach.yaml"
        path.write_text(text)
        cfg = load_launch(path)
    _setup_logging(args.quiet)
    if not args.quiet:
        assert cfg.sync is not None
        print(f"attach: {cfg.path}: namespace {args.namespace or cfg.namespace}, the link to "
              f"{format_address(*cfg.sync.address)}; receives {', '.join(cfg.sync.receives) or 'nothing'}; "
              f"sends {', '.join(cfg.sync.sends) or 'nothing'}", file=sys.stderr)
    sup = Supervisor(cfg, namespace=args.namespace if args.config else None, run_dir=args.out,
                     duration_s=args.duration,
                     progress=not args.quiet)
    code = sup.run()
    if sup.run_dir is not None and not args.config and (sup.run_dir / "attach.yaml") != cfg.path:
        import shutil

        shutil.copy(cfg.path, sup.run_dir / "attach.yaml")  # the run's record of what ran
    if sup.run_dir is not None:
        from ballu_rt.cli.run_summary import report_run

        report_run(sup.summary(), quiet=args.quiet)
    return code


def point_at(cfg: Any, host: str, port: int) -> Any:
    """``cfg`` with its sync daemon connecting to ``host:port`` (the sync process gets ``--connect``, which
    overrides its ``--from`` file's address, and the summary says the same)."""
    from ballu_rt.sync.config import format_address

    assert cfg.sync is not None
    address = format_address(host, port)
    procs = tuple(dataclasses.replace(p, args=(*p.args, "--connect", address)) if p.module == SYNC_MODULE
                  else p for p in cfg.processes)
    if not any(p.module == SYNC_MODULE for p in cfg.processes):
        raise BalluError(f"{cfg.path}: no process runs {SYNC_MODULE}: nothing would connect to {address}")
    return dataclasses.replace(cfg, processes=procs, sync=dataclasses.replace(cfg.sync, connect=(host, port)))


def robot_sync_section(args: argparse.Namespace) -> tuple[dict[str, Any], str]:
    """The robot's running launch file's ``sync:`` section (its daemon JSON) and namespace, asked of its
    agent."""
    from ballu_rt.supervisor.remote import AgentClient

    with AgentClient.connect(args.robot, args.key) as robot:
        listing = robot.call("list")["supervisors"]
    linked = [s for s in listing if s.get("sync") and s["sync"].get("role") == "robot"]
    if not linked:
        running = ", ".join(s["namespace"] for s in listing) or "none"
        raise BalluError(f"{args.robot}: no launch file with a sync: section (role robot) runs there "
                         f"(running: {running}); start one, e.g. `ballu-rt up --host {args.robot} "
                         "offboard-robot.yaml`")
    if len(linked) > 1:
        raise BalluError(f"{args.robot}: several launch files with a sync link run there "
                         f"({', '.join(s['namespace'] for s in linked)}): attach to one with --config FILE")
    return linked[0]["sync"], linked[0]["namespace"]


def workstation_launch(section: dict[str, Any], host: str, namespace: str, key_file: Path | None) -> str:
    """The workstation's half of the robot's sync section: the daemon and the logger, as a launch file."""
    import json

    from ballu_rt.config.paths import find_config_file
    from ballu_rt.sync.config import format_address
    from ballu_rt.sync.keys import default_key_path

    def entry(c: dict[str, Any]) -> Any:  # a renamed channel stays renamed: {FROM: TO}
        target = c.get("receiver", c["name"])
        return c["name"] if target == c["name"] else {c["name"]: target}

    from ballu_rt.node.heartbeat import heartbeat_channel, remote_heartbeat_channel

    beats = list(section.get("heartbeats", []))
    mirrored = [c for c in section["channels"] if c["name"] not in {heartbeat_channel(n) for n in beats}]
    up_entries = [entry(c) for c in mirrored if c["direction"] == "up"]
    down_entries = [entry(c) for c in mirrored if c["direction"] == "down"]
    up = [c.get("receiver", c["name"]) for c in mirrored if c["direction"] == "up"]  # written here
    down = [c["name"] for c in mirrored if c["direction"] == "down"]  # read here
    beat_channels = [remote_heartbeat_channel(n) for n in beats]
    key = (key_file.expanduser().resolve() if key_file is not None else default_key_path())
    channels = find_config_file("channels.yaml", "channel table")
    heartbeat = section.get("limits", {}).get("heartbeat_s", 0.2)

    def seq(items: list[str]) -> str:
        return json.dumps(items)

    lines = [
        "# Generated by `ballu-rt attach`: the workstation half of the robot's sync link (run it again with",
        "# `ballu-rt up THIS_FILE`). The robot's half is the launch file running there.",
        f"namespace: {namespace}",
        f"channels: {json.dumps(str(channels))}",
        "clock: wall",
        f"run_dir: {json.dumps(str(Path('out') / 'attach' / namespace))}",
        "defaults:",
        "  restart: {policy: on-failure, backoff_s: 0.5, backoff_max_s: 5.0, max_restarts: 5, window_s: 60}",
        "  stop_timeout_s: 5.0",
    ]
    if down:
        lines.append(f"external_writers: {seq(down)}   # what the robot receives: a controller, teleop, ...")
    lines += [
        "processes:",
        "  sync:",
        f"    module: {SYNC_MODULE}",
        "    args: [--from, \"{launch_file}\"]",
        *([f"    reads: {seq(down)}"] if down else []),
        f"    writes: {seq([*up, 'link'])}",
        "  logger:",
        "    module: ballu_rt.nodes.logger",
        "    rate_hz: 50",
        "    args: [--out, \"{run_dir}/log\"]",
        f"    reads: {seq(list(dict.fromkeys([*up, *down, 'link', 'events', *beat_channels])))}",
        "    after: [sync]",
        "sync:",
        "  role: workstation",
        f"  connect: {format_address(host, int(section['port']))}",
        f"  key_file: {json.dumps(str(key))}",
        f"  up: {json.dumps(up_entries)}",
        f"  down: {json.dumps(down_entries)}",
        *([f"  heartbeats: {seq(beats)}"] if beats else []),
        f"  heartbeat_s: {heartbeat!r}",
        "",
    ]
    return "\n".join(lines)
