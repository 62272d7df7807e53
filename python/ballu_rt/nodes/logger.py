"""The logger node: chosen bus channels into rotating MCAP files (``ballu_rt.log.writer``).

Stream channels are read with a cursor, so every record is logged, or the loss is counted exactly (and
warned about); latest channels are logged each time they change. On ``clock=sim`` the logger handles every
clock tick (and, with ``--tick-after controller``, only once the controller has handled it): together with
the simulator bridge's lockstep this logs every record of every tick. On wall time it drains the channels at
``--rate-hz`` (default 50 Hz).

    python -m ballu_rt.nodes.logger -n sim --channels clock,sim_truth,knee_cmd --out out/log

It logs the channels connected to its reads (the launch file's ``reads`` of this process, see
``ballu_rt.node.ports``); started by hand, ``--channels`` or every channel but the heartbeats. Files go to
``--out`` (default ``$BALLU_RUN_DIR/log``).

A restarted logger (the supervisor restarts it into the same folder) first repairs the files its predecessor
left incomplete (``ballu_rt.log.recover``: no footer, no summary; one log line per file), then catches up:
for each stream channel it takes the last sequence number logged from this bus (the files' ``ballu-rt``
metadata names the bus: namespace and creation time) and reads the ring from its oldest record on, dropping
what is already logged, so that the records published while no logger ran are logged after all; those the
ring no longer holds are counted lost (and warned about). A latest channel's current record is logged once at
start, as on a fresh start. In a folder without logs of this bus, stream channels start at "now", but for
``events``, which is logged from the oldest record the ring holds: the run's first lines come before the
logger is up.

Log times are Unix epoch ns (``ballu_rt.log.times``): on wall time the records' monotonic publish times
plus CLOCK_REALTIME − CLOCK_MONOTONIC measured at start; on ``clock=sim`` the Unix time at the start of the
run plus the simulated time of the clock tick the record was logged at (a restarted logger takes the run's
start from its predecessor's files of this bus, so log time goes on where it was). The ``events`` channel is
written as ``foxglove.Log`` messages, each named after the process that wrote it (its node, from the
heartbeats; the supervisor; else ``pid N``).
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
import time
from pathlib import Path
from typing import Any

from ballu_rt.config.cli_options import add_out
from ballu_rt.config.cli_types import non_negative_float, positive_float
from ballu_rt.errors import BalluError
from ballu_rt.node import heartbeat as hb
from ballu_rt.node.node import Node, Tick
from ballu_rt.node.ports import PORTS_ENV, Ports
from ballu_rt.supervisor.config import EVENTS_CHANNEL, REMOTE_EVENTS_CHANNEL

#: Channels of event records: written to MCAP as foxglove.Log, read from the ring's oldest record.
EVENT_CHANNELS = (EVENTS_CHANNEL, REMOTE_EVENTS_CHANNEL)

log = logging.getLogger("ballu_rt.node")

LOSS_WARNING_EVERY_S = 5.0


class LoggerNode(Node):
    """Records bus channels into MCAP files (JSON messages with JSON schemas)."""

    default_name = "logger"
    default_rate_hz = 50.0
    ports = Ports(any_reads=True)

    @classmethod
    def add_arguments(cls, parser: argparse.ArgumentParser) -> None:
        parser.add_argument("--channels", default=None, metavar="CH[,CH]",
                            help="started by hand: the channels to log (default: all but the heartbeats); "
                                 "under a supervisor the launch file's reads")
        add_out(parser, "the MCAP files into DIR (default $BALLU_RUN_DIR/log)")
        parser.add_argument("--prefix", default="log", help="file name prefix (default 'log')")
        parser.add_argument("--chunk-kb", type=positive_float, default=64.0,
                            help="chunk size: a SIGKILL loses at most the chunk being filled (default 64)")
        parser.add_argument("--flush-interval-s", type=positive_float, default=1.0,
                            help="close the chunk at least this often (bounds the loss in time, default 1)")
        parser.add_argument("--rotate-mb", type=non_negative_float, default=256.0,
                            help="start a new file past this size (0: never)")
        parser.add_argument("--rotate-s", type=positive_float, default=None,
                            help="start a new file after this long")

    @classmethod
    def check_arguments(cls, args: argparse.Namespace) -> None:
        import ballu_rt.log.writer  # noqa: F401 - the MCAP writer: a missing extra shows here, not mid-run

    def setup(self) -> None:
        from ballu_rt.log.schema import fits_foxglove_log
        from ballu_rt.log.times import LogTime
        from ballu_rt.log.writer import McapLogWriter

        a = self.args
        supervised = self.supervised = bool(os.environ.get(PORTS_ENV))
        if a.channels is not None and supervised:
            raise BalluError("--channels is for a logger started by hand: under a supervisor it logs the "
                             "launch file's reads")
        if supervised:
            names = list(dict.fromkeys(self.wiring.reads.values()))
        elif a.channels is not None:
            names = [c for c in a.channels.split(",") if c]
        else:
            names = [c for c in self.bus.channels() if not c.startswith(hb.PREFIX)]
        if not names:
            raise BalluError("nothing to log: no channel connected to the logger's reads")
        unknown = [c for c in names if c not in self.bus.channels()]
        if unknown:
            known = ", ".join(self.bus.channels())
            raise BalluError(f"no channel {unknown[0]!r} on the bus (channels: {known})")
        out = Path(a.out) if a.out else Path(os.environ.get("BALLU_RUN_DIR", ".")) / "log"
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            raise BalluError(f"cannot create the log folder {out}: {err.strerror}") from None
        self._recover_folder(out)
        bus_id = {"namespace": self.bus.namespace,
                  "bus_created_ns": str(self.bus.header().get("created_realtime_ns", ""))}
        sim_zero = self._sim_time_zero(out, bus_id) if self.clock == "sim" else None
        self.log = McapLogWriter(out, prefix=a.prefix, chunk_bytes=int(a.chunk_kb * 1024),
                                 flush_interval_s=a.flush_interval_s,
                                 rotate_bytes=int(a.rotate_mb * 2**20) if a.rotate_mb else None,
                                 rotate_s=a.rotate_s,
                                 metadata={**bus_id, "channels": ",".join(names), "clock": self.clock},
                                 log_time=LogTime.measure(sim_time_zero_unix_ns=sim_zero))
        self._names: dict[int, str] = {}
        self._heartbeats: dict[str, Any] = {}
        self.lost: dict[str, int] = dict.fromkeys(names, 0)
        self.skip_upto: dict[str, int] = {}  # catching up: records up to this seq are in the files
        resume = self._resume_points(out, bus_id, names)
        self.readers: list[tuple[str, Any]] = []
        for name in names:
            kind = self.bus.table.channel(name).kind
            dtype = self.bus.dtype(name)
            self.log.add_channel(name, dtype, {"kind": kind},
                                 foxglove_log=name in EVENT_CHANNELS and fits_foxglove_log(dtype),
                                 source_name=self._source_name)
            self.readers.append((name, self._reader(name, resume.get(name))))
        self.log.open()
        self._loss_warned_s = 0.0
        log.info("%s: logging %s into %s", self.name, ", ".join(names), self.log.files[-1])

    def _recover_folder(self, out: Path) -> None:
        """Repair the incomplete files left in the folder (a logger killed before it closed them)."""
        if not out.is_dir():
            return
        from ballu_rt.log.recover import has_summary, recover_file, remove_stale_temporaries

        for stale in remove_stale_temporaries(out):
            log.info("%s: removed %s (the temporary file of a recovery that was killed)", self.name, stale)
        for path in sorted(out.glob("*.mcap")):
            try:
                if has_summary(path):
                    continue
                # Heartbeats while a large file is rewritten: the supervisor's ready timeout is about being
                # alive, and a repair of a few hundred MB takes seconds.
                report = recover_file(path, progress=lambda _done: self.heartbeat())
            except (BalluError, OSError) as err:
                log.warning("%s: %s: cannot recover it: %s", self.name, path, err)
                continue
            log.info("%s: %s", self.name, report.line())

    def _sim_time_zero(self, out: Path, bus_id: dict[str, str]) -> int:
        """The Unix time of simulated time 0: the run's, from the files a predecessor left of this bus, else
        now minus the simulated time now (0 before the simulator's first tick: the logger starts first)."""
        from ballu_rt.log.resume import run_metadata
        from ballu_rt.log.times import SIM_ZERO_KEY

        if bus_id["bus_created_ns"]:
            before = run_metadata(out, bus_id).get(SIM_ZERO_KEY, "")
            if before.lstrip("-").isdigit():
                return int(before)
        sample = self.bus.reader("clock").read() if "clock" in self.bus.channels() else None
        return time.time_ns() - (int(sample.record["sim_time_ns"]) if sample is not None else 0)

    def _source_name(self, pid: int) -> str:
        """The name of the process ``pid`` for a foxglove.Log message: a node's (its heartbeat says its pid),
        the supervisor's (this logger's parent under a supervisor), else ``pid N``."""
        name = self._names.get(pid)
        if name is None:
            if self.supervised:
                self._names[os.getppid()] = "supervisor"
            for channel in self.bus.channels():
                if channel.startswith(hb.PREFIX):
                    if channel not in self._heartbeats:
                        self._heartbeats[channel] = self.bus.reader(channel)
                    sample = self._heartbeats[channel].read()
                    if sample is not None and int(sample.record["pid"]) > 0:
                        self._names[int(sample.record["pid"])] = channel[len(hb.PREFIX):]
            name = self._names.get(pid, f"pid {pid}")
        return name

    def _resume_points(self, out: Path, bus_id: dict[str, str], names: list[str]) -> dict[str, int]:
        """Per stream channel already logged from this bus: the bus sequence number of its last record."""
        streams = [n for n in names if self.bus.table.channel(n).kind == "stream"]
        if not streams or not bus_id["bus_created_ns"]:
            return {}
        from ballu_rt.log.resume import last_logged, unwrap

        logged = last_logged(out, bus_id)
        newest = {c["name"]: int(c["seq"]) for c in self.bus.info()}
        points = {}
        for name in streams:
            if name in logged:
                seq = unwrap(logged[name], newest.get(name, 0))
                if seq is not None:
                    points[name] = seq
        return points

    def _reader(self, name: str, last_logged: int | None) -> Any:
        """A stream reader at "now", or, for a stream channel logged before, at the oldest record in the ring:
        the records from ``last_logged + 1`` on are logged, those no longer in the ring counted lost. A latest
        reader counts the record there now as new: it is logged once at start."""
        if self.bus.table.channel(name).kind == "latest":
            return self.bus.reader(name, start="oldest")
        if last_logged is None:
            # The run's events from its beginning: the supervisor's first lines (and an early failure of a
            # node started beside this logger) come before the logger is up.
            return self.bus.reader(name, start="oldest" if name in EVENT_CHANNELS else "now")
        reader = self.bus.reader(name, start="oldest")
        first = int(reader.next_seq)
        gone = max(0, first - last_logged - 1)
        self.lost[name] += gone
        self.skip_upto[name] = last_logged
        if gone:
            log.warning("%s: %s: catching up after seq %d, logged before: %d records published meanwhile "
                        "are no longer in the ring (lost), logging from seq %d", self.name, name, last_logged,
                        gone, first)
        else:
            log.info("%s: %s: catching up after seq %d, logged before", self.name, name, last_logged)
        return reader

    def run(self) -> None:
        # On simulated time: every clock tick, so that no latest record is overwritten unseen.
        if self.clock == "sim":
            self.rate_hz = 0.0
        self.run_fixed_rate(self.rate_hz or 0.0, self.clock)

    def drain(self, sim_time_ns: int | None = None) -> None:
        """Log what is new on every channel (on simulated time: as on the bus at ``sim_time_ns``)."""
        for name, reader in self.readers:
            if reader.kind == "stream":
                batch = reader.read_new()
                if batch.lost:
                    self.lost[name] += batch.lost
                if len(batch):
                    records, t_ns, seqs = batch.records, batch.t_ns, batch.seqs
                    floor = self.skip_upto.get(name)
                    if floor is not None:  # catching up: drop what the files already have
                        if int(seqs[-1]) > floor:
                            del self.skip_upto[name]
                        keep = seqs > floor
                        records, t_ns, seqs = records[keep], t_ns[keep], seqs[keep]
                    self.log.write(name, records, t_ns, seqs, sim_time_ns)
            else:
                sample = reader.read_new()
                if sample is not None:
                    self.log.write(name, _one(sample.record), [sample.t_ns], [sample.seq], sim_time_ns)
        now = time.monotonic()
        if any(self.lost.values()) and now - self._loss_warned_s >= LOSS_WARNING_EVERY_S:
            self._loss_warned_s = now
            log.warning("%s: records lost so far (fell behind, or gone from the ring while none ran): %s",
                        self.name, ", ".join(f"{k} {v}" for k, v in self.lost.items() if v))

    def step(self, tick: Tick) -> None:
        self.drain(tick.sim_time_ns if self.clock == "sim" else None)

    def teardown(self) -> None:
        if hasattr(self, "log"):
            self.drain(max(self.sim_time_ns, 0) if self.clock == "sim" else None)
            self.log.close()
            total = sum(self.log.counts.values())
            lost = ", ".join(f"{k} {v}" for k, v in self.lost.items() if v)
            log.info("%s: %d records in %s; lost: %s", self.name, total,
                     ", ".join(str(p) for p in self.log.files), lost or "none")


def _one(record: Any) -> Any:
    """A record (numpy void scalar) as a one-element array, the writer's unit."""
    import numpy as np

    out = np.empty(1, dtype=record.dtype)
    out[0] = record
    return out


if __name__ == "__main__":
    sys.exit(LoggerNode.main())
