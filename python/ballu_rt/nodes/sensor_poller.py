"""The sensor poller node: the robot's I²C chips read at their rates, samples on ``imu``, ``tof``,
``joint_enc``.

The reading is done by a C++ thread (``ballu_rt._core.hw.SensorPoller``, cpp/include/ballu/onboard/
sensor_poller.hpp, which says why a thread in a node and not a C++ process): the IMU at its output rate
(``sensors.imu_sample_rate_hz``, or that divided by ``--imu-divisor``), each ToF at its timing budget
(``hardware.tof_timing_budget_ms``), the four encoders together at ``hardware.encoder_rate_hz``; SCHED_FIFO
with ``--rt-priority`` (or the launch file's ``rt_priority``, which the thread inherits) where permitted. This
node, at ``--rate-hz`` (default 5), publishes each chip's health on ``sensor_health`` and warns the operator
(``events``) when a chip fails or recovers; a failed chip never stops the others.

``--i2c linux`` (default) opens ``/dev/i2c-N`` (``hardware.i2c_bus``, or ``--device``); ``--i2c emulated``
attaches register-level emulated chips at the robot's addresses instead, with the transfer time of
``hardware.i2c_clock_hz``. With the ``hil_sensors`` role connected (config/hil.yaml), the simulator's
physical values are fed into the emulated chips as they arrive: hardware in the loop.

    python -m ballu_rt.nodes.sensor_poller -n robot --robot ballu3              # on the Pi
    python -m ballu_rt.nodes.sensor_poller -n hil --robot ballu3 --i2c emulated
"""

from __future__ import annotations

import argparse
import logging
import sys
import time
from typing import Any

from ballu_rt import hw
from ballu_rt.config.cli_options import add_robot, add_set
from ballu_rt.config.cli_types import non_negative_int, positive_int
from ballu_rt.errors import BalluError
from ballu_rt.node.node import Node, Tick
from ballu_rt.node.ports import Port, Ports
from ballu_rt.robot import DEFAULT_ROBOT

log = logging.getLogger("ballu_rt.node")


class SensorPollerNode(Node):
    """Owns the I²C bus: IMU, ToF and encoder samples to the bus; chip health to sensor_health."""

    default_name = "sensor_poller"
    default_rate_hz = 5.0
    ports = Ports(reads=(Port("hil_sensors", False, "physical values for the emulated chips (HIL)"),),
                  writes=(Port("imu", False, "ISM330DHCX samples"),
                          Port("tof", False, "VL53L0X ranges"),
                          Port("joint_enc", False, "AM4096 angles"),
                          Port("sensor_health", False, "each chip's health")))

    @classmethod
    def add_arguments(cls, parser: argparse.ArgumentParser) -> None:
        add_robot(parser, DEFAULT_ROBOT, what=", for the chips' addresses, rates and full scales")
        add_set(parser)
        parser.add_argument("--i2c", choices=("linux", "emulated"), default="linux",
                            help="linux: /dev/i2c-N of hardware.i2c_bus; emulated: register-level emulated "
                                 "chips (tests, HIL)")
        parser.add_argument("--device", help="the I²C device (default /dev/i2c-<hardware.i2c_bus>)")
        parser.add_argument("--imu-divisor", type=positive_int, default=1, metavar="N",
                            help="publish every Nth IMU sample period (poll at ODR/N)")
        parser.add_argument("--rt-priority", type=non_negative_int, default=0,
                            help="SCHED_FIFO priority of the polling thread (0: inherit the process's)")

    @classmethod
    def check_arguments(cls, args: argparse.Namespace) -> None:
        from ballu_rt.robot import load_robot

        load_robot(args.robot, dict(args.set))

    def setup(self) -> None:
        from ballu_rt.robot import load_robot

        a = self.args
        self.robot = load_robot(a.robot, dict(a.set))
        hwm = hw.core()
        self.i2c = hw.open_i2c(self.robot, emulated=a.i2c == "emulated", device=a.device)
        channels = {role: (self.channel(role, "writes") if self.connected(role, "writes") else "")
                    for role in ("imu", "tof", "joint_enc")}
        if not any(channels.values()):
            raise BalluError(f"node {self.name}: none of imu, tof, joint_enc is connected: nothing to poll")
        self.poller = hwm.SensorPoller(self.i2c, self.bus._core,
                                       hw.poller_config(self.robot, imu_divisor=a.imu_divisor,
                                                        rt_priority=a.rt_priority, channels=channels))
        self.feeder = None
        if self.connected("hil_sensors"):
            if a.i2c != "emulated":
                raise BalluError(f"node {self.name}: the hil_sensors role feeds emulated chips: run with "
                                 "--i2c emulated")
            self.feeder = hwm.HilFeeder(self.i2c, self.bus._core, self.channel("hil_sensors"),
                                        hw.hil_config(self.robot))
            self.feeder.start()
            self._wait_for_first_values()
        ok = self.poller.init()
        log.info("%s: %s on %s: %d of %d chips answered", self.name, self.robot.name, self.i2c.name(), ok,
                 len(self.poller.report()["sensors"]))
        self.poller.start()
        note = self.poller.report()["realtime_note"]
        if note:  # --rt-priority asked for and refused (no CAP_SYS_NICE / RLIMIT_RTPRIO): it still runs
            log.warning("%s: %s; polling at normal priority", self.name, note)
        self.health_w = self.writer("sensor_health", optional=True)
        self.health_rec = self.health_w.new_record() if self.health_w is not None else None
        self.states: dict[str, str] = {}
        self._report_states(self.poller.report(), initial=True)

    def _wait_for_first_values(self, timeout_s: float = 10.0) -> None:
        """HIL: the chips hold physics from the first poll on (else the first samples read zeros)."""
        assert self.feeder is not None
        end = time.monotonic() + timeout_s
        while not self.stopping and self.feeder.report()["updates"] == 0 and time.monotonic() < end:
            time.sleep(0.01)
            self.heartbeat()

    def _report_states(self, report: dict[str, Any], initial: bool = False) -> None:
        from ballu_rt.nodes.events import warn

        for s in report["sensors"]:
            name, state = s["name"], s["state"]
            old = self.states.get(name)
            if state != old and not (initial and state == "ok"):
                if state == "failed":
                    warn(self.name, self.bus.namespace, f"{name} failed: {s['last_error'] or 'no answer'}")
                elif old == "failed":
                    warn(self.name, self.bus.namespace, f"{name} recovered ({state})")
            self.states[name] = state

    def step(self, tick: Tick) -> None:
        report = self.poller.report()
        if report["error"]:
            raise BalluError(f"sensor poller stopped: {report['error']}")
        if self.feeder is not None and self.feeder.report()["error"]:
            raise BalluError(f"HIL feeder stopped: {self.feeder.report()['error']}")
        self._report_states(report)
        if self.health_w is not None:
            self._publish_health(report)

    def _publish_health(self, report: dict[str, Any]) -> None:
        r = self.health_rec
        by_name = {s["name"]: s for s in report["sensors"]}
        width = r["state"].shape[0]
        for i, name in enumerate(hw.SENSOR_NAMES[:width]):
            s = by_name.get(name)
            if s is None:  # not polled here: failed, never seen
                r["state"][i], r["samples"][i], r["errors"][i], r["last_good_ns"][i] = 2, 0, 0, 0
                r["period_p50_ns"][i] = r["period_p99_ns"][i] = 0
                continue
            r["state"][i] = hw.HEALTH_STATES.index(s["state"])
            r["samples"][i] = s["samples"]
            r["errors"][i] = s["errors"]
            r["last_good_ns"][i] = s["last_good_ns"]
            r["period_p50_ns"][i] = s["period"]["p50_ns"]
            r["period_p99_ns"][i] = s["period"]["p99_ns"]
        r["t_ns"] = time.monotonic_ns()
        self.health_w.write(r)

    def teardown(self) -> None:
        for part in (getattr(self, "poller", None), getattr(self, "feeder", None)):
            if part is not None:
                part.stop()
        report = getattr(self, "poller", None) and self.poller.report()
        if report:
            parts = [f"{s['name']} {s['samples']} samples ({s['state']}, {s['errors']} errors)"
                     for s in report["sensors"]]
            log.info("%s: %s", self.name, "; ".join(parts))


def summary_table(report: dict[str, Any]) -> list[dict[str, Any]]:
    """One row per chip (for tools and benchmarks): name, state, samples, rate, period p50/p99 in ms."""
    rows = []
    for s in report["sensors"]:
        p = s["period"]
        rows.append({"name": s["name"], "state": s["state"], "samples": s["samples"], "errors": s["errors"],
                     "retries": s["retries"], "rate_hz": s["rate_hz"],
                     "period_p50_ms": p["p50_ns"] * 1e-6, "period_p99_ms": p["p99_ns"] * 1e-6,
                     "period_max_ms": p["max_ns"] * 1e-6})
    return rows


def main(argv: Any = None) -> int:
    return SensorPollerNode.main(argv)


if __name__ == "__main__":
    sys.exit(main())

