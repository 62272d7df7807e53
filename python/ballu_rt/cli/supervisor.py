"""`ballu-rt up | status | stop | restart | logs`: run a launch file and talk to its supervisor."""

from __future__ import annotations

import argparse
import logging
import sys
import time
from pathlib import Path
from typing import Any

from ballu_rt.config.cli_options import add_duration, add_host, add_namespace, add_out, add_quiet
from ballu_rt.config.cli_types import non_negative_int, positive_float
from ballu_rt.errors import BalluError
from ballu_rt.sync import AGENT_PORT


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("up", help="run a launch file in the foreground (Ctrl-C or `ballu-rt stop` stops it)",
                       description="Create the bus of the launch file's namespace, start its processes in "
                                   "dependency order, restart them by policy, and remove everything on stop.")
    p.add_argument("config", help="launch file (a path, e.g. config/sim.yaml, or a name looked up in the "
                                  "configuration folders, e.g. sim)")
    add_namespace(p, "the launch file's namespace", env=False)
    add_out(p, "this run's logs into DIR (default: a new <the launch file's run_dir>/<timestamp>)",
            old=("--run-dir",))
    add_duration(p, None, "stop after this much of the launch file's clock (simulated time for clock: sim)",
                 default_text="default: run until stopped", old=())
    p.add_argument("--config-dir", metavar="DIR", type=Path,
                   help="the folder the launch file's relative paths (channels, ...) and {config_dir} refer "
                        "to "
                        "(default: the file's own; the robot's agent runs a file sent from a workstation "
                        "against the robot's configuration folder)")
    p.add_argument("--check", action="store_true", help="only validate the launch file and print the plan")
    p.add_argument("--no-progress", action="store_true", help="no progress bar for --duration")
    p.add_argument("--no-after-stop", action="store_true", help="skip the launch file's after_stop commands")
    add_host(p, AGENT_PORT,
             "; the file is sent, checked against the robot's files and started there in the background")
    add_quiet(p)
    p.set_defaults(func=_up)

    def with_namespace(parser: argparse.ArgumentParser) -> None:
        add_namespace(parser, "$BALLU_BUS, else the only supervisor running")
        add_host(parser, AGENT_PORT)
        add_quiet(parser)

    p = sub.add_parser("status", help="processes of a running supervisor: pid, state, restarts, loop timing")
    with_namespace(p)
    p.add_argument("--json", action="store_true", help="print the raw status as JSON")
    p.set_defaults(func=_status)

    p = sub.add_parser("stop", help="stop a running supervisor and everything it runs")
    with_namespace(p)
    p.add_argument("--timeout", type=positive_float, default=60.0,
                   help="seconds to wait for the stop (default 60)")
    p.set_defaults(func=_stop)

    p = sub.add_parser("restart", help="restart one process of a running supervisor")
    with_namespace(p)
    p.add_argument("name")
    p.set_defaults(func=_restart)

    p = sub.add_parser("logs", help="print (or follow) the output of one supervised process")
    with_namespace(p)
    p.add_argument("name")
    p.add_argument("-f", "--follow", action="store_true", help="keep printing new output (Ctrl-C ends)")
    p.add_argument("--tail", type=non_negative_int, default=0, metavar="N",
                   help="only the last N lines (0: all)")
    p.set_defaults(func=_logs)


def _setup_logging(quiet: bool) -> None:
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("%(asctime)s.%(msecs)03d supervisor: %(message)s", "%H:%M:%S"))
    handler.setLevel(logging.WARNING if quiet else logging.INFO)  # quiet on the console only: the run's
    logger = logging.getLogger("ballu_rt.supervisor")             # supervisor.log and events keep it all
    logger.handlers[:] = [handler]
    logger.setLevel(logging.INFO)
    logger.propagate = False


def _up(args: argparse.Namespace) -> int:
    from ballu_rt.config.paths import resolve_config_path

    if args.host:
        return _remote_up(args)
    from ballu_rt.supervisor.config import load_launch

    cfg = load_launch(resolve_config_path(args.config, ".yaml", "launch file"), args.config_dir)
    namespace = args.namespace or cfg.namespace
    if args.check:
        return _check_launch(cfg, namespace, args.duration)
    from ballu_rt.supervisor.daemon import Supervisor

    _setup_logging(args.quiet)
    sup = Supervisor(cfg, namespace=args.namespace, run_dir=args.out, duration_s=args.duration,
                     progress=not (args.no_progress or args.quiet), after_stop=not args.no_after_stop)
    code = sup.run()
    if sup.run_dir is not None:
        from ballu_rt.cli.run_summary import report_run

        report_run(sup.summary(), quiet=args.quiet)
    return code


def _check_launch(cfg: Any, namespace: str, duration_s: float | None) -> int:
    """The launch file's own checks passed (load_launch); now each module is imported and each node's
    command line checked in a child process."""
    from ballu_rt.supervisor.daemon import preflight

    problems = preflight(cfg, namespace, duration_s)
    print(f"{cfg.path}: namespace '{namespace}', clock {cfg.clock}, {len(cfg.processes)} processes in start "
          "order:")
    for spec in cfg.processes:
        what = spec.module or " ".join(spec.command or ())
        after = f" after {', '.join(spec.after)}" if spec.after else ""
        lockstep = f", in lockstep with {', '.join(spec.lockstep_with)}" if spec.lockstep_with else ""
        verdict = "OK" if problems.get(spec.name) is None else f"ERROR: {problems[spec.name]}"
        print(f"  {spec.name:<14} {what}{after}{lockstep}  [restart {spec.restart.policy.value}]  {verdict}")
    if cfg.sync is not None:
        print(f"  sync: {cfg.sync.summary()}")
    for i, step in enumerate(cfg.after_stop):
        error = problems.get(f"after_stop[{i}]")
        if error is not None:
            print(f"  after_stop[{i}]  {step.module}  ERROR: {error}")
    bad = [name for name, error in problems.items() if error is not None]
    if bad:
        print(f"ballu-rt: error: {len(bad)} of the launch file's processes cannot start: {', '.join(bad)}",
              file=sys.stderr)
        return 2
    print(f"{cfg.path}: OK")
    return 0


def _client(namespace: str | None) -> Any:
    from ballu_rt.supervisor.control_socket import connect_supervisor

    return connect_supervisor(namespace)


def _check(reply: dict[str, Any]) -> dict[str, Any]:
    if not reply.get("ok"):
        raise BalluError(reply.get("error", "the supervisor refused the request"))
    return reply


def _fmt(value: Any, spec: str, unit: str = "") -> str:
    if value is None:
        return "-"
    return f"{value:{spec}}{unit}"


def format_status(st: dict[str, Any]) -> str:
    sim = f", sim time {st['sim_time_s']:.2f} s" if st.get("sim_time_s") is not None else ""
    lines = [f"namespace {st['namespace']} (supervisor pid {st['pid']}, up {st['uptime_s']:.0f} s{sim}"
             f"{', STOPPING' if st['stopping'] else ''})  run dir {st['run_dir']}"]
    header = ("PROCESS", "PID", "STATE", "RESTARTS", "RATE (wall)", "OVERRUNS", "JITTER p99", "HEARTBEAT",
              "NOTE")
    rows = [header]
    for p in st["processes"]:
        rate = "-"
        if p["rate_hz"] is not None:
            rate = f"{p['rate_hz']:.1f}" + (f"/{p['target_rate_hz']:g} Hz" if p["target_rate_hz"] else " Hz")
        rows.append((p["name"], _fmt(p["pid"], "d"), p["state"], str(p["restarts"]), rate,
                     _fmt(p["overruns"], "d"), _fmt(p["jitter_p99_us"], ".0f", " µs"),
                     _fmt(p["heartbeat_age_s"], ".2f", " s ago"), p["reason"]))
    widths = [max(len(r[i]) for r in rows) for i in range(len(header) - 1)]
    for r in rows:
        lines.append("  ".join(c.ljust(w) for c, w in zip(r, widths, strict=False)) + "  " + r[-1])
    return "\n".join(line.rstrip() for line in lines)


def format_link(link: dict[str, Any]) -> str:
    state = "up" if link["connected"] else "DOWN"
    parts = [f"link {state}", f"rtt {link['rtt_ns'] * 1e-6:.2f} ms" if link["rtt_ns"] else "rtt -",
             f"reconnects {link['reconnects']}",
             f"sent {link['records_sent']} records / {link['bytes_sent'] / 1e6:.1f} MB",
             f"received {link['records_received']} / {link['bytes_received'] / 1e6:.1f} MB"]
    if link["newest_remote_age_ns"] >= 0:
        parts.append(f"newest remote value {link['newest_remote_age_ns'] * 1e-9:.3f} s old")
    if not link["connected"] and link["last_error"]:
        parts.append(f"last error: {link['last_error']}")
    if link["age_s"] > 5:
        parts.append(f"(record {link['age_s']:.0f} s old: is ballu-syncd running?)")
    return ", ".join(parts)


def link_status(namespace: str) -> dict[str, Any] | None:
    from ballu_rt.sync.status import link_status as newest

    return newest(namespace)


def _status(args: argparse.Namespace) -> int:
    import json

    if args.host:
        return _remote_status(args)

    with _client(args.namespace) as client:
        st = _check(client.request("status"))
    from ballu_rt.sync.status import format_remote_heartbeats, remote_heartbeats

    link = link_status(st["namespace"])
    beats = remote_heartbeats(st["namespace"])
    if args.json:
        print(json.dumps({**st, "link": link, "remote_heartbeats": beats}, indent=2))
    else:
        print(format_status(st) + (f"\n{format_link(link)}" if link else "")
              + (f"\n{format_remote_heartbeats(beats)}" if beats else ""))
    return 0


def _stop(args: argparse.Namespace) -> int:
    if args.host:
        return _remote_stop(args)
    with _client(args.namespace) as client:
        st = _check(client.request("status"))
        _check(client.request("stop"))
        try:
            _check(client.receive(timeout_s=args.timeout))
        except TimeoutError:
            raise BalluError(f"the supervisor of '{st['namespace']}' did not stop within "
                             f"{args.timeout:g} s") from None
    print(f"stopped namespace {st['namespace']}")
    return 0


def _restart(args: argparse.Namespace) -> int:
    if args.host:
        with _agent(args) as robot:
            _check(robot.forward("restart", args.namespace, name=args.name)[0])
        print(f"restarting {args.name} on {args.host}")
        return 0
    with _client(args.namespace) as client:
        _check(client.request("restart", name=args.name))
    print(f"restarting {args.name}")
    return 0


def _logs(args: argparse.Namespace) -> int:
    from ballu_rt.supervisor.control_socket import SupervisorNotRunning

    if args.host:
        return _remote_logs(args)

    with _client(args.namespace) as client:
        path = Path(_check(client.request("logs", name=args.name))["path"])
    if not path.exists():
        print(f"({args.name} has written nothing yet: {path})", file=sys.stderr)
        if not args.follow:
            return 0
    with open(path, "rb") if path.exists() else _wait_open(path) as f:
        data = f.read()
        if args.tail:
            data = b"\n".join(data.split(b"\n")[-args.tail - 1:])
        sys.stdout.buffer.write(data)
        sys.stdout.flush()
        if not args.follow:
            return 0
        last_check = time.monotonic()
        while True:
            chunk = f.read()
            if chunk:
                sys.stdout.buffer.write(chunk)
                sys.stdout.flush()
                continue
            if time.monotonic() - last_check > 1.0:  # end when the supervisor is gone
                last_check = time.monotonic()
                try:
                    _client(args.namespace).close()
                except (SupervisorNotRunning, BalluError):
                    return 0
            time.sleep(0.1)


def _wait_open(path: Path) -> Any:
    while not path.exists():
        time.sleep(0.1)
    return open(path, "rb")


# --- the same commands on the robot, through the sync link to its agent (ballu_rt.supervisor.remote) -------
def _agent(args: argparse.Namespace) -> Any:
    from ballu_rt.supervisor.remote import AgentClient

    return AgentClient.connect(args.host, args.key)


def _remote_status(args: argparse.Namespace) -> int:
    import json

    with _agent(args) as robot:
        st = _check(robot.forward("status", args.namespace)[0])
    link = st.pop("link", None)  # the robot's own link record (its sync daemon's), when it has one
    if args.json:
        print(json.dumps({**st, "link": link, "host": args.host}, indent=2))
    else:
        print(f"on {args.host}: " + format_status(st) + (f"\n{format_link(link)}" if link else ""))
    return 0


def _remote_stop(args: argparse.Namespace) -> int:
    with _agent(args) as robot:
        namespace = _check(robot.forward("status", args.namespace)[0])["namespace"]
        replies = robot.forward("stop", namespace, replies=2, timeout_s=args.timeout)
    for reply in replies:
        _check(reply)
    print(f"stopped namespace {namespace} on {args.host}")
    return 0


def _remote_up(args: argparse.Namespace) -> int:
    from ballu_rt.config.paths import resolve_config_path

    if args.out is not None or args.config_dir is not None:
        raise BalluError("--out and --config-dir are the robot's with --host: its agent chooses the run "
                         "folder and checks the file against its own configuration folder")
    path = resolve_config_path(args.config, ".yaml", "launch file")
    with _agent(args) as robot:
        reply = robot.request("up", timeout_s=300.0 if args.check else 90.0, name=path.name,
                              text=path.read_text(), namespace=args.namespace, duration_s=args.duration,
                              check=args.check)
    if args.check:
        sys.stdout.write(reply.get("output", ""))
        if not reply.get("ok"):
            print(f"ballu-rt: error: {args.host}: the launch file does not pass the robot's check",
                  file=sys.stderr)
            return 2
        return 0
    _check(reply)
    if not args.quiet:
        print(f"started {path.name} on {args.host}: namespace {reply['namespace']} (supervisor pid "
              f"{reply['pid']}), run dir {reply['run_dir']} there\n"
              f"  ballu-rt status --host {args.host} -n {reply['namespace']}    # watch it\n"
              f"  ballu-rt stop --host {args.host} -n {reply['namespace']}      # stop it")
    return 0


def _remote_logs(args: argparse.Namespace) -> int:
    """The process's output file on the robot, read in chunks through the agent (``log_read``); ``-f``
    polls until the robot's supervisor is gone."""
    import base64

    from ballu_rt.supervisor.remote import RemoteError

    def read(robot: Any, offset: int) -> dict[str, Any]:
        return robot.request("log_read", namespace=args.namespace, name=args.name, offset=offset,
                             max_bytes=256 * 1024)

    with _agent(args) as robot:
        reply = _check(read(robot, -256 * 1024 if args.tail else 0))
        data = base64.b64decode(reply["data_b64"])
        if args.tail:
            data = b"\n".join(data.split(b"\n")[-args.tail - 1:])
        while True:
            sys.stdout.buffer.write(data)
            sys.stdout.flush()
            offset = reply["offset"]
            if not args.follow and (not data or offset >= reply["size"]):
                return 0
            if not data:
                time.sleep(0.3)
            try:
                reply = read(robot, offset)
            except RemoteError:
                if args.follow:
                    return 0  # the link is gone: say so? the error is the last word
                raise
            if not reply.get("ok"):
                if args.follow:
                    return 0  # the supervisor is gone: the end of its output
                _check(reply)
            data = base64.b64decode(reply["data_b64"])
