"""The supervisor: owns the bus of a namespace and every process of a launch file, from `up` to cleanup.

One thread, one event loop: a selector over the control socket, its connections and a self-pipe that turns
signals (SIGCHLD, SIGTERM, SIGINT) into wake-ups. Each turn reaps children, applies restart policies, starts
processes whose dependencies are ready, checks heartbeats (readiness, watchdog) and the run's duration.

Stopping is orderly: processes get SIGTERM one after the other in reverse start order (the simulator before
the controller before the logger, so the log holds everything), SIGKILL after their ``stop_timeout_s``; then
the bus segment is removed, the ``after_stop`` commands run (plots from the log) and the namespace is
released. The whole stop takes at most the launch file's ``stop_timeout_s``. A run ends on ``ballu-rt stop``,
SIGTERM/SIGINT, its ``--duration``, a ``required`` process ending, or every process having ended for good;
``up`` then exits 0, or 1 if a process failed.

A run that cannot go on ends too, with exit status 1, rather than hang: a process waiting to start after
one that failed, a process in lockstep with one that ended for good (``lockstep_with``), a simulated clock
that stood still for ``stall_timeout_s``, or the bus failing under it.
"""

from __future__ import annotations

import contextlib
import datetime
import logging
import os
import selectors
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, ClassVar

from ballu_rt.bus.errors import BusError
from ballu_rt.bus.text import encode_text
from ballu_rt.errors import BalluError
from ballu_rt.node import heartbeat as hb
from ballu_rt.supervisor import paths
from ballu_rt.supervisor.config import LaunchConfig
from ballu_rt.supervisor.control_socket import Connection, ControlServer
from ballu_rt.supervisor.lock import ChildrenFile, NamespaceLock
from ballu_rt.supervisor.notify import Notifier
from ballu_rt.supervisor.process import State, SupervisedProcess

log = logging.getLogger("ballu_rt.supervisor")

MAX_SLEEP_S = 0.05   # the loop looks at heartbeats, deadlines and the clock at least this often


class RunBus:
    """The supervisor's use of the bus: create it, a heartbeat channel per node; read heartbeats, clock."""

    def __init__(self, cfg: LaunchConfig, namespace: str) -> None:
        from ballu_rt.bus import Bus, BusError

        self.namespace = namespace
        self.table = cfg.bus_table()
        segment = paths.bus_segment_path(namespace)
        if segment.exists():
            # We hold the namespace lock, so no supervisor owns this segment: a previous one was killed.
            log.warning("bus segment %s exists, left by a supervisor that did not stop cleanly: replacing it",
                        segment)
        try:
            self.bus = Bus.create(namespace, self.table, replace_stale=True)
        except BusError as err:
            raise BalluError(f"cannot create the bus of namespace '{namespace}': {err}") from None
        self._heartbeats = {name: self.bus.reader(hb.heartbeat_channel(name)) for name in cfg.names
                            if cfg.process(name).heartbeat}
        self._clock = self.bus.reader("clock") if "clock" in cfg.channel_names else None
        self.events = EventWriter(self.bus.writer("events")) if cfg.supervisor_writes_events else None

    failed: str | None = None  # why the bus stopped working (removed, replaced, truncated); None: it works

    def _read(self, reader: Any) -> Any | None:
        """``reader.read()``; a bus that fails (removed, replaced, damaged under us) is reported once and
        reads as None from then on: the supervisor stops the run instead of dying."""
        from ballu_rt.bus import BusError

        if reader is None or self.failed is not None:
            return None
        try:
            return reader.read()
        except BusError as err:
            self.failed = str(err)
            return None

    def heartbeat(self, name: str) -> Any | None:
        """The latest heartbeat sample of a node (record, seq, t_ns), or None."""
        return self._read(self._heartbeats.get(name))

    def sim_time_s(self) -> float | None:
        sample = self._read(self._clock)
        return None if sample is None else float(sample.record["sim_time_ns"]) * 1e-9

    def remove(self) -> None:

        if self.events is not None:
            self.events.close()
            self.events = None
        self._heartbeats.clear()
        self._clock = None
        bus, self.bus = self.bus, None
        if not bus.remove_self():  # removed or replaced behind our back: leave any new segment alone
            log.warning("the bus segment of '%s' was removed or replaced during the run", self.namespace)
        del bus


class EventWriter(logging.Handler):
    """The supervisor's log lines onto the ``events`` channel, so that a log of the run holds them too."""

    CODE = 1  # events code of a supervisor log line
    SEVERITY: ClassVar[dict[int, int]] = {logging.DEBUG: 0, logging.INFO: 1, logging.WARNING: 2,
                                          logging.ERROR: 3}

    def __init__(self, writer: Any) -> None:
        super().__init__(logging.INFO)
        self.writer = writer
        self.record = writer.new_record()
        self.size = self.record["text"].shape[0]
        log.addHandler(self)

    def emit(self, record: logging.LogRecord) -> None:
        try:
            r = self.record
            r["t_ns"] = time.monotonic_ns()
            r["source_pid"] = os.getpid()
            r["severity"] = self.SEVERITY.get(record.levelno, 3 if record.levelno > logging.ERROR else 1)
            r["code"] = self.CODE
            r["text"] = encode_text(record.getMessage(), self.size, truncate=True)  # cut on a character
            self.writer.write(r)
        except BusError:  # the bus is gone (the run stops because of it): the log file keeps the lines
            self.close()
        except Exception:  # logging must never break the supervisor
            self.handleError(record)

    def close(self) -> None:
        log.removeHandler(self)
        self.writer.close()
        super().close()
        self.record = None


def make_run_dir(cfg: LaunchConfig, run_dir: str | Path | None) -> Path:
    """``--out`` as given, else a fresh ``<config run_dir>/<timestamp>`` with a ``latest`` symlink."""
    if run_dir is not None:
        path = Path(run_dir).resolve()
        path.mkdir(parents=True, exist_ok=True)
        return path
    base = Path(cfg.run_dir).resolve()
    stamp = datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
    path = base / stamp
    n = 1
    while path.exists():
        n += 1
        path = base / f"{stamp}-{n}"
    path.mkdir(parents=True)
    latest = base / "latest"
    with contextlib.suppress(OSError):
        if latest.is_symlink() or latest.exists():
            latest.unlink()
        latest.symlink_to(path.name)
    return path


def placeholders(cfg: LaunchConfig, namespace: str, run_dir: Path, name: str) -> dict[str, str]:
    """The values of the launch file's ``{placeholders}`` for one process."""
    return {"run_dir": str(run_dir), "namespace": namespace, "config_dir": str(cfg.base_dir),
            "launch_file": str(cfg.path),
            "python": sys.executable, "name": name}


def child_env(cfg: LaunchConfig, spec: Any, namespace: str, run_dir: Path, duration_s: float | None
              ) -> dict[str, str]:
    """What the supervisor adds to a process's environment (before the launch file's own ``env``)."""
    env = {"BALLU_BUS": namespace, "BALLU_NODE": spec.name, "BALLU_RUN_DIR": str(run_dir),
           "BALLU_CLOCK": spec.clock, "BALLU_PORTS": spec.ports_json(), "PYTHONUNBUFFERED": "1"}
    if cfg.config_dir is not None:  # `up --config-dir DIR`: the processes look for files there first too
        from ballu_rt.config.paths import CONFIG_DIR_ENV

        search = (str(cfg.config_dir), os.environ.get(CONFIG_DIR_ENV, ""))
        env[CONFIG_DIR_ENV] = ":".join(p for p in search if p)
    if spec.rate_hz is not None:
        env["BALLU_RATE_HZ"] = repr(spec.rate_hz)
    if spec.lockstep_with:
        env["BALLU_LOCKSTEP_WITH"] = ",".join(spec.lockstep_with)
    if duration_s is not None and cfg.clock == "sim":
        env["BALLU_DURATION_S"] = repr(duration_s)  # the simulator bridge stops exactly there
    return env


def preflight(cfg: LaunchConfig, namespace: str, duration_s: float | None = None) -> dict[str, str | None]:
    """``up --check``: every module process imported and its command line checked, in a child process
    (``supervisor.preflight``): {name: None if fine, else the error}."""
    from ballu_rt.supervisor.preflight import check_processes

    run_dir = Path(cfg.run_dir).resolve() / "<run>"
    channels = list(cfg.bus_table().channels()) if cfg.table is not None else []  # the bus it will create
    requests = []
    for spec in cfg.processes:
        if spec.module is None:
            continue
        subst = placeholders(cfg, namespace, run_dir, spec.name)
        env = child_env(cfg, spec, namespace, run_dir, duration_s)
        env.update({k: v.format_map(subst) for k, v in spec.env.items()})
        requests.append({"name": spec.name, "module": spec.module, "args": spec.argv(subst)[3:], "env": env,
                         "channels": channels})
    for i, step in enumerate(cfg.after_stop):
        if step.module is not None:
            requests.append({"name": f"after_stop[{i}]", "module": step.module, "args": [], "env": {}})
    return check_processes(requests)


class Supervisor:
    def __init__(self, cfg: LaunchConfig, *, namespace: str | None = None, run_dir: str | Path | None = None,
                 duration_s: float | None = None, progress: bool = True, after_stop: bool = True) -> None:
        self.cfg = cfg
        self.namespace = namespace or cfg.namespace
        self.duration_s = duration_s
        self.progress = progress
        self.after_stop = after_stop
        self._run_dir_arg = run_dir
        self.run_dir: Path | None = None
        self.procs: list[SupervisedProcess] = []
        self.bus: RunBus | None = None
        self.stopping = False
        self.stop_reason = ""
        self._stop_waiters: list[Connection] = []
        self._signal_r = self._signal_w = -1
        self.selector = selectors.DefaultSelector()
        self.started_wall_s = 0.0
        self.exit_code = 0
        self._children: ChildrenFile | None = None
        self.last_status: dict[str, Any] | None = None
        self._stop_deadline_s: float | None = None
        self._sim_time_s: float | None = None      # the clock as last seen, and since when (stall check)
        self._sim_time_seen_s = 0.0
        self.notifier = Notifier.from_environ()  # Type=notify, WatchdogSec=; does nothing outside systemd

    # -- lifecycle ------------------------------------------------------------------------------------------
    def run(self) -> int:
        """Run until stopped (control socket, SIGTERM/SIGINT, duration, a required process ending)."""
        lock = NamespaceLock(self.namespace)
        lock.acquire({"config": str(self.cfg.path)})  # first: a refused `up` must not make a run folder
        self.run_dir = make_run_dir(self.cfg, self._run_dir_arg)
        lock.update({"config": str(self.cfg.path), "run_dir": str(self.run_dir)})
        file_handler = logging.FileHandler(self.run_dir / "supervisor.log")
        file_handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(message)s"))
        log.addHandler(file_handler)
        children = ChildrenFile(self.namespace)
        server = None
        try:
            for leftover in children.kill_leftovers():
                log.warning("killed %s, left running by a supervisor that did not stop cleanly", leftover)
            if self.cfg.channels_path is not None:
                self.bus = RunBus(self.cfg, self.namespace)
            self._install_signals()
            server = ControlServer(paths.socket_path(self.namespace), self.selector, self._handle)
            self._children = children
            self.procs = [SupervisedProcess(spec, self.run_dir / "proc", self._child_env(spec),
                                            self._subst(spec.name)) for spec in self.cfg.processes]
            log.info("namespace '%s' up: %d processes, run dir %s", self.namespace, len(self.procs),
                     self.run_dir)
            self.started_wall_s = time.monotonic()
            self._loop()
        finally:
            try:
                self._stop_all_now()
                if self.bus is not None:
                    self.bus.remove()
                    self.bus = None
                children.remove()
                for conn in self._stop_waiters:
                    conn.send({"ok": True, "stopped": True})
                self._run_after_stop()
            finally:
                if server is not None:
                    server.close()
                self._restore_signals()
                for p in self.procs:
                    p.close()
                lock.release()
                log.info("namespace '%s' down%s", self.namespace,
                         f" ({self.stop_reason})" if self.stop_reason else "")
                log.removeHandler(file_handler)
                file_handler.close()
        return self.exit_code

    def _subst(self, name: str) -> dict[str, str]:
        assert self.run_dir is not None
        return placeholders(self.cfg, self.namespace, self.run_dir, name)

    def _child_env(self, spec: Any) -> dict[str, str]:
        assert self.run_dir is not None
        return child_env(self.cfg, spec, self.namespace, self.run_dir, self.duration_s)

    def request_stop(self, reason: str) -> None:
        if not self.stopping:
            log.info("stopping: %s", reason)
            self.last_status = self.status()  # rates and heartbeats as they were, for the run's summary
            self.notifier.stopping(reason)
            self.stopping = True
            self.stop_reason = reason
            self._stop_deadline_s = time.monotonic() + self.cfg.stop_timeout_s

    def fail_run(self, reason: str) -> None:
        """Stop the run because it cannot go on; ``up`` exits 1."""
        if not self.stopping:
            log.error("%s", reason)
            self.exit_code = 1
            self.request_stop(reason)

    # -- signals --------------------------------------------------------------------------------------------
    def _install_signals(self) -> None:
        self._signal_r, self._signal_w = os.pipe2(os.O_NONBLOCK | os.O_CLOEXEC)
        self._old_wakeup = signal.set_wakeup_fd(self._signal_w, warn_on_full_buffer=False)
        self._old_handlers = {}
        for sig in (signal.SIGTERM, signal.SIGINT, signal.SIGHUP):
            self._old_handlers[sig] = signal.signal(sig, self._on_stop_signal)
        self._old_handlers[signal.SIGCHLD] = signal.signal(signal.SIGCHLD, lambda *_: None)
        self.selector.register(self._signal_r, selectors.EVENT_READ, self._drain_signals)

    def _on_stop_signal(self, signum: int, _frame: Any) -> None:
        self.request_stop(f"received {signal.Signals(signum).name}")

    def _drain_signals(self) -> None:
        with contextlib.suppress(BlockingIOError):
            while os.read(self._signal_r, 512):
                pass

    def _restore_signals(self) -> None:
        if self._signal_r < 0:
            return
        for sig, handler in self._old_handlers.items():
            signal.signal(sig, handler)
        signal.set_wakeup_fd(self._old_wakeup)
        with contextlib.suppress(KeyError, ValueError):
            self.selector.unregister(self._signal_r)
        os.close(self._signal_r)
        os.close(self._signal_w)
        self._signal_r = self._signal_w = -1

    # -- the loop -------------------------------------------------------------------------------------------
    def _loop(self) -> None:
        bar = self._progress_bar()
        try:
            while True:
                now = time.monotonic()
                self.notifier.tick(now, self.procs)  # READY=1 once up; WATCHDOG=1 only while the loop turns
                changed = self._reap(now)
                if not self.stopping:
                    changed |= self._start_ready(now)
                    self._check_heartbeats(now)
                    self._check_duration(bar)
                    self._check_waits(now)
                    self._check_finished()
                    if self.bus is not None and self.bus.failed is not None:
                        self.fail_run(f"the bus failed: {self.bus.failed}")
                else:
                    if self._step_stop(now):
                        break
                if changed and self._children is not None:
                    self._children.write({p.name: p.pid for p in self.procs if p.pid is not None})
                for key, _ in self.selector.select(self._sleep_s(time.monotonic())):
                    key.data()
        finally:
            if bar is not None:
                bar.close()

    def _sleep_s(self, now: float) -> float:
        deadlines = [p.next_start_s for p in self.procs
                     if p.state == State.BACKOFF and p.next_start_s is not None]
        if not deadlines:
            return MAX_SLEEP_S
        return max(0.0, min(MAX_SLEEP_S, min(deadlines) - now))

    def _reap(self, now: float) -> bool:
        changed = False
        for p in self.procs:
            if p.poll(now):
                changed = True
                if p.spec.required and p.state in (State.EXITED, State.FAILED) and not self.stopping:
                    if p.state == State.FAILED or (p.last_exit or 0) != 0:
                        self.exit_code = 1
                        self.request_stop(f"required process '{p.name}' ended: {p.reason}")
                    else:  # a clean end at the run's duration (the simulator ends there): the duration
                        self._check_duration(None)
                        if not self.stopping:
                            self.request_stop(f"required process '{p.name}' ended: {p.reason}")
                if p.state == State.FAILED:
                    self.exit_code = 1
        return changed

    def _dependency_ok(self, p: SupervisedProcess) -> bool:
        by_name = {q.name: q for q in self.procs}
        return all(by_name[d].state == State.RUNNING or (by_name[d].state == State.EXITED and
                                                           by_name[d].last_exit == 0) for d in p.spec.after)

    def _start_ready(self, now: float) -> bool:
        changed = False
        for p in self.procs:
            if p.state == State.PENDING and self._dependency_ok(p):
                p.spawn(now)
                changed = True
            elif p.state == State.PENDING:
                waiting = [d for d in p.spec.after if self._by_name(d).state != State.RUNNING]
                p.reason = f"waiting for {', '.join(waiting)}"
            elif p.state == State.BACKOFF and p.next_start_s is not None and now >= p.next_start_s:
                p.spawn(now)
                changed = True
        return changed

    def _by_name(self, name: str) -> SupervisedProcess:
        for p in self.procs:
            if p.name == name:
                return p
        raise BalluError(f"unknown process '{name}' (known: {', '.join(q.name for q in self.procs)})")

    def _check_heartbeats(self, now: float) -> None:
        if self.bus is None:
            return
        now_ns = time.monotonic_ns()
        for p in self.procs:
            if not p.spec.heartbeat or not p.state.alive or p.state == State.STOPPING:
                continue
            sample = self.bus.heartbeat(p.name)
            fresh = sample is not None and int(sample.record["pid"]) == p.pid
            if p.state == State.STARTING:
                if fresh:
                    p.mark_ready(now)
                    log.info("%s: running (first heartbeat after %.2f s)", p.name, now - p.started_at_s)
                elif now - p.started_at_s > p.spec.ready_timeout_s:
                    p.fail(now, f"no heartbeat within ready_timeout_s = {p.spec.ready_timeout_s:g} s")
            elif p.state == State.RUNNING and p.spec.watchdog_s is not None and fresh:
                age_s = (now_ns - sample.t_ns) * 1e-9
                if age_s > p.spec.watchdog_s:
                    p.fail(now, f"heartbeat {age_s:.2f} s old (watchdog_s = {p.spec.watchdog_s:g} s)")

    def _progress_bar(self) -> Any:
        if self.duration_s is None or not self.progress:
            return None
        from tqdm import tqdm

        unit = "sim s" if self.cfg.clock == "sim" else "s"
        return tqdm(total=self.duration_s, unit=unit, desc=f"{self.namespace}", file=sys.stderr,
                    bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.1f}/{total:.1f} " + unit
                               + " [{elapsed}]",
                    mininterval=0.5 if sys.stderr.isatty() else 5.0)

    def _elapsed_s(self) -> float:
        if self.cfg.clock == "sim" and self.bus is not None:
            return self.bus.sim_time_s() or 0.0
        return time.monotonic() - self.started_wall_s

    def _check_duration(self, bar: Any) -> None:
        if self.duration_s is None:
            return
        elapsed = self._elapsed_s()
        if bar is not None:
            bar.update(min(elapsed, self.duration_s) - bar.n)  # update() honours tqdm's mininterval
        if elapsed >= self.duration_s:
            clock = "simulated" if self.cfg.clock == "sim" else "wall"
            self.request_stop(f"ran for {self.duration_s:g} {clock} seconds")

    def _check_waits(self, now: float) -> None:
        """A run that cannot go on stops (exit 1) instead of hanging: a process waiting to start after one
        that ended badly, a process in lockstep with one that ended for good, a simulated clock standing
        still."""
        by_name = {p.name: p for p in self.procs}
        for p in self.procs:
            if p.state == State.PENDING:
                for dep in p.spec.after:
                    d = by_name[dep]
                    if d.state.final and not (d.state == State.EXITED and d.last_exit == 0):
                        self.fail_run(f"'{p.name}' cannot start: it starts after '{dep}', which "
                                      f"{d.state.value}: {d.reason}")
                        return
            elif p.state.alive:
                for partner in p.spec.lockstep_with:
                    d = by_name[partner]
                    if d.state.final:
                        reason = (f"'{p.name}' cannot go on: it runs in lockstep with '{partner}', which "
                                  f"{d.state.value}: {d.reason}")
                        if d.state == State.EXITED and d.last_exit == 0:
                            self.request_stop(reason)
                        else:
                            self.fail_run(reason)
                        return
        self._check_stall(now)

    def _check_stall(self, now: float) -> None:
        if self.cfg.clock != "sim" or self.cfg.stall_timeout_s is None or self.bus is None:
            return
        t = self.bus.sim_time_s()
        if t is None:
            return  # no tick yet: starting is watched by the ready timeouts and the dependency checks
        if t != self._sim_time_s:
            self._sim_time_s, self._sim_time_seen_s = t, now
            return
        if now - self._sim_time_seen_s > self.cfg.stall_timeout_s:
            waiting = [f"{p.name} ({p.state.value})" for p in self.procs if p.state != State.RUNNING]
            self.fail_run(f"the simulated clock stood still at {t:.2f} s for {self.cfg.stall_timeout_s:g} s "
                          f"(stall_timeout_s){'; not running: ' + ', '.join(waiting) if waiting else ''}")

    def _check_finished(self) -> None:
        if self.procs and all(p.state.final for p in self.procs):
            self.request_stop("every process has ended")

    # -- stopping -------------------------------------------------------------------------------------------
    def _step_stop(self, now: float) -> bool:
        """One step of the orderly stop; True when every process is down. The whole stop takes at most the
        launch file's ``stop_timeout_s``: whatever still runs then is killed."""
        for p in self.procs:
            if p.state in (State.PENDING, State.BACKOFF):
                p.request_stop(now)
        left_s = (self._stop_deadline_s or now) - now
        if left_s <= 0:  # the poll of the next turns SIGKILLs whoever is past its deadline
            late = [p for p in self.procs if p.state.alive]
            for p in late:
                if p.state != State.STOPPING:
                    p.request_stop(now, 0.0)
                elif p.stop_deadline_s is not None and p.stop_deadline_s > now:
                    p.stop_deadline_s = now
                else:
                    continue
                log.warning("%s: still running at the run's stop deadline (stop_timeout_s = %g s)", p.name,
                            self.cfg.stop_timeout_s)
            return not late
        if any(p.state == State.STOPPING for p in self.procs):
            return False  # one at a time, in reverse start order
        for p in reversed(self.procs):
            if p.state.alive:
                p.request_stop(now, min(p.spec.stop_timeout_s, left_s))
                return False
        return True

    def _stop_all_now(self) -> None:
        """Last resort (an exception in the loop): SIGTERM everyone, wait, SIGKILL stragglers."""
        alive = [p for p in self.procs if p.popen is not None and p.popen.returncode is None]
        if not alive:
            return
        now = time.monotonic()
        for p in reversed(alive):
            p.request_stop(now)
        deadline = now + max(p.spec.stop_timeout_s for p in alive)
        while time.monotonic() < deadline and any(p.popen.poll() is None for p in alive):  # type: ignore[union-attr]
            time.sleep(0.01)
        for p in alive:
            p.signal(signal.SIGKILL)
            with contextlib.suppress(subprocess.TimeoutExpired):
                p.popen.wait(timeout=2.0)  # type: ignore[union-attr]
            p.poll(time.monotonic())

    def _run_after_stop(self) -> None:
        if not self.cfg.after_stop or self.run_dir is None or not self.after_stop:
            return
        log_path = self.run_dir / "proc" / "after_stop.log"
        log_path.parent.mkdir(parents=True, exist_ok=True)
        with open(log_path, "ab") as out:
            for step in self.cfg.after_stop:
                argv = step.argv(self._subst("after_stop"))
                log.info("after stop: %s", " ".join(argv))
                try:
                    code = subprocess.call(argv, stdout=out, stderr=subprocess.STDOUT,
                                           stdin=subprocess.DEVNULL, timeout=step.timeout_s,
                                           start_new_session=True)
                except OSError as err:
                    log.error("after stop: cannot run %s: %s", argv[0], err)
                    self.exit_code = self.exit_code or 1
                    continue
                except subprocess.TimeoutExpired:  # call() has killed it
                    log.error("after stop: %s killed after its timeout_s = %g s (see %s)", " ".join(argv),
                              step.timeout_s, log_path)
                    self.exit_code = self.exit_code or 1
                    continue
                if code != 0:
                    out.flush()
                    last = _last_line(log_path)
                    log.error("after stop: %s exited with code %d%s (see %s)", " ".join(argv), code,
                              f": {last}" if last else "", log_path)
                    self.exit_code = self.exit_code or 1

    # -- control socket -------------------------------------------------------------------------------------
    def _handle(self, request: dict[str, Any], conn: Connection) -> dict[str, Any] | None:
        cmd = request["cmd"]
        if cmd == "status":
            return {"ok": True, **self.status()}
        if cmd == "stop":
            self._stop_waiters.append(conn)
            self.request_stop("`ballu-rt stop`")
            return {"ok": True, "stopping": True}
        if cmd in ("restart", "logs"):
            name = request.get("name")
            if not isinstance(name, str):
                return {"ok": False, "error": f"'{cmd}' needs a process name"}
            p = self._by_name(name)
            if cmd == "logs":
                return {"ok": True, "path": str(p.log_path), "state": p.state.value}
            return self._restart(p)
        if cmd == "event":  # a node's warning (ballu_rt.nodes.events): on the terminal and in `events`
            log.warning("%s: %s", request.get("name", "?"), request.get("text", ""))
            return {"ok": True}
        return {"ok": False, "error": f"unknown command {cmd!r} (status, stop, restart, logs, event)"}

    def _restart(self, p: SupervisedProcess) -> dict[str, Any]:
        if self.stopping:
            return {"ok": False, "error": "the supervisor is stopping"}
        now = time.monotonic()
        if p.state.alive:
            p.manual_restart = True
            p.request_stop(now)
        elif p.state == State.PENDING:
            return {"ok": False, "error": f"'{p.name}' has not started yet ({p.reason})"}
        else:  # backoff, exited, failed, stopped: start again with a fresh start limit
            p.tracker = type(p.tracker)(p.spec.restart)
            p.state, p.next_start_s, p.reason = State.BACKOFF, now, "restart requested"
        log.info("%s: restart requested", p.name)
        return {"ok": True}

    def summary(self) -> dict[str, Any]:
        """What the run did, once it is over: why it stopped, its exit status, and per process its final
        state, restarts and the loop rate it last reported (from the status taken when the stop began)."""
        rates = {r["name"]: r for r in (self.last_status or {}).get("processes", [])}
        procs = []
        for p in self.procs:
            seen = rates.get(p.name, {})
            procs.append({"name": p.name, "state": p.state.value, "reason": p.reason, "starts": p.starts,
                          "restarts": p.tracker.total, "last_exit": p.last_exit,
                          "rate_hz": seen.get("rate_hz"), "target_rate_hz": p.spec.rate_hz,
                          "overruns": seen.get("overruns"), "log": str(p.log_path),
                          "last_output": p.tail})
        return {"namespace": self.namespace, "config": str(self.cfg.path), "clock": self.cfg.clock,
                "run_dir": str(self.run_dir) if self.run_dir is not None else None,
                "stop_reason": self.stop_reason, "exit_code": self.exit_code,
                "wall_s": time.monotonic() - self.started_wall_s if self.started_wall_s else 0.0,
                "sim_time_s": (self.last_status or {}).get("sim_time_s"), "processes": procs}

    def status(self) -> dict[str, Any]:
        now = time.monotonic()
        now_ns = time.monotonic_ns()
        rows = []
        for p in self.procs:
            row: dict[str, Any] = {
                "name": p.name, "pid": p.pid, "state": p.state.value, "reason": p.reason,
                "restarts": p.tracker.total, "starts": p.starts, "last_exit": p.last_exit,
                "uptime_s": (now - p.started_at_s) if p.state.alive else None,
                "rate_hz": None, "target_rate_hz": p.spec.rate_hz, "overruns": None, "jitter_p99_us": None,
                "heartbeat_age_s": None, "sim_time_s": None, "log": str(p.log_path),
            }
            sample = self.bus.heartbeat(p.name) if self.bus is not None and p.spec.heartbeat else None
            if sample is not None and p.pid is not None and int(sample.record["pid"]) == p.pid:
                rec = sample.record
                row.update(rate_hz=float(rec["rate_hz"]), overruns=int(rec["overruns"]),
                           jitter_p99_us=float(rec["jitter_p99_us"]),
                           heartbeat_age_s=(now_ns - int(sample.t_ns)) * 1e-9,
                           target_rate_hz=float(rec["target_rate_hz"]) or p.spec.rate_hz,
                           sim_time_s=(float(rec["sim_time_ns"]) * 1e-9 if int(rec["sim_time_ns"]) >= 0
                                       else None))
            rows.append(row)
        return {"namespace": self.namespace, "config": str(self.cfg.path),
                "config_dir": str(self.cfg.base_dir), "run_dir": str(self.run_dir),
                "pid": os.getpid(), "stopping": self.stopping, "uptime_s": now - self.started_wall_s,
                "clock": self.cfg.clock,
                "sim_time_s": self.bus.sim_time_s() if self.bus is not None else None,
                "processes": rows}


def _last_line(path: Path) -> str:
    """The last non-empty line of a (small) output file."""
    try:
        with open(path, "rb") as f:
            f.seek(max(0, f.seek(0, os.SEEK_END) - 4096))
            lines = [ln for ln in f.read().decode(errors="replace").splitlines() if ln.strip()]
    except OSError:
        return ""
    return lines[-1].strip() if lines else ""
