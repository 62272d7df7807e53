"""The servo driver node: ``knee_cmd`` to the two knee servos' PWM, what was sent on ``servo_cmd``, a
watchdog.

A C++ thread (``ballu_rt._core.hw.ServoBridge``, cpp/include/ballu/onboard/servo_bridge.hpp) waits for each
knee command, maps the knee targets to servo angles through the tendon four-bar (``ballu_rt.model.four_bar``)
and hands them to the servo core (``ServoDriver``, cpp/include/ballu/drivers/servo.hpp): per-servo
calibration angle ↔ pulse (``hardware.servo_*``), the range and rate limits of the robot file's ``servos``,
and the watchdog: a command older than ``hardware.servo_watchdog_timeout_ms`` (measured from its publish
stamp) puts the knees in ``hardware.servo_safe_state`` within that timeout, says so on ``servo_cmd``
(``watchdog_tripped``) and warns the operator (``events``). None of it needs this Python loop, which only
reports (``--rate-hz``, default 20).

Outputs (``--pwm``, default ``hardware.servo_output``): ``sysfs`` — the Pi's hardware PWM under ``--pwm-root``
(default /sys/class/pwm), chip ``hardware.pwm_chip``, channels ``hardware.pwm_left/right_channel``;
``pca9685`` — a PCA9685 on /dev/i2c-``hardware.i2c_bus``; ``fake`` — an in-memory sysfs tree that enforces the
kernel's rules (tests and HIL, where ``servo_cmd`` carries the pulses to the simulator).

On SIGTERM the knees go to the safe state before the node exits.

    python -m ballu_rt.nodes.servo_driver -n robot --robot ballu3
    python -m ballu_rt.nodes.servo_driver -n hil --robot ballu3 --pwm fake
"""

from __future__ import annotations

import argparse
import logging
import sys
import time
from typing import Any

from ballu_rt import hw
from ballu_rt.config.cli_options import add_robot, add_set
from ballu_rt.config.cli_types import non_negative_int, positive_float
from ballu_rt.errors import BalluError
from ballu_rt.node.node import Node, Tick
from ballu_rt.node.ports import Port, Ports
from ballu_rt.robot import DEFAULT_ROBOT

log = logging.getLogger("ballu_rt.node")


class ServoDriverNode(Node):
    """knee_cmd → PWM (calibration, limits, watchdog) → servo_cmd."""

    default_name = "servo_driver"
    default_rate_hz = 20.0
    ports = Ports(reads=(Port("knee_cmd", doc="the knee targets"),),
                  writes=(Port("servo_cmd", doc="the pulses sent, and the watchdog's state"),))

    @classmethod
    def add_arguments(cls, parser: argparse.ArgumentParser) -> None:
        add_robot(parser, DEFAULT_ROBOT, what=", for the servos' calibration, limits and safe state")
        add_set(parser)
        parser.add_argument("--pwm", choices=("sysfs", "pca9685", "fake"),
                            help="the PWM outputs (default: the robot file's hardware.servo_output)")
        parser.add_argument("--pwm-root", default="/sys/class/pwm",
                            help="sysfs PWM root (default %(default)s)")
        parser.add_argument("--device", help="pca9685: the I²C device (default /dev/i2c-<hardware.i2c_bus>)")
        parser.add_argument("--watchdog-timeout-ms", type=positive_float,
                            help="override hardware.servo_watchdog_timeout_ms")
        parser.add_argument("--rt-priority", type=non_negative_int, default=0,
                            help="SCHED_FIFO priority of the command thread (0: inherit the process's)")

    @classmethod
    def check_arguments(cls, args: argparse.Namespace) -> None:
        from ballu_rt.robot import load_robot

        load_robot(args.robot, dict(args.set))

    def setup(self) -> None:
        from ballu_rt.robot import load_robot

        a = self.args
        self.robot = robot = load_robot(a.robot, dict(a.set))
        hwm = hw.core()
        kind = a.pwm or robot.hardware.servo_output
        h = robot.hardware
        # what the outputs refer to (the sysfs tree, the I²C bus and chip) is kept alive with them
        self.outputs, self._keep = hw.servo_outputs(robot, kind, pwm_root=a.pwm_root, device=a.device)
        self.pwm_kind = kind
        self.driver = hwm.ServoDriver(self.outputs, hw.servo_config(robot,
                                                                    watchdog_timeout_ms=a.watchdog_timeout_ms))
        self.opened = False
        try:
            self.driver.open()
            self.opened = True
        except OSError as err:  # names the output and the errno (EBUSY: another driver has it, ...)
            hint = ("is `dtoverlay=pwm-2chan` in /boot/firmware/config.txt, and the user in group gpio? "
                    "`--pwm fake` for no hardware") if kind == "sysfs" else "`--pwm fake` for no hardware"
            raise BalluError(f"cannot open the servo outputs: {err.strerror or err} ({hint})") from None
        self.driver.start()
        knee, servo = hw.knee_servo_table(robot)
        self.bridge = hwm.ServoBridge(self.driver, self.bus._core, {
            "knee_cmd_channel": self.channel("knee_cmd"),
            "servo_cmd_channel": self.channel("servo_cmd", "writes"),
            "knee_table_rad": knee, "servo_table_rad": servo, "rt_priority": a.rt_priority})
        self.bridge.start()
        note = self.bridge.report()["realtime_note"]
        if note:
            log.warning("%s: %s; the command thread runs at normal priority", self.name, note)
        self.trips = 0
        self.pwm_error = ""
        log.info("%s: %s servos on %s, watchdog %.0f ms, safe state %s", self.name, robot.name,
                 ", ".join(o.name() for o in self.outputs),
                 a.watchdog_timeout_ms or h.servo_watchdog_timeout_ms, h.servo_safe_state)

    def step(self, tick: Tick) -> None:
        from ballu_rt.nodes.events import warn

        rep = self.bridge.report()
        if rep["error"]:
            raise BalluError(f"servo bridge stopped: {rep['error']}")
        st = self.driver.status()
        if st["trips"] > self.trips:
            self.trips = st["trips"]
            if rep["commands"]:  # the first trip (no command yet) is the start, not news
                age_ms = (time.monotonic_ns() - rep["last_command_ns"]) * 1e-6
                warn(self.name, self.bus.namespace,
                     f"watchdog: no knee_cmd for {age_ms:.0f} ms: knees "
                     f"{self.robot.hardware.servo_safe_state}")
        if st["pwm_error_what"] != self.pwm_error:
            self.pwm_error = st["pwm_error_what"]
            if self.pwm_error:
                warn(self.name, self.bus.namespace, f"PWM: {self.pwm_error}")

    def teardown(self) -> None:
        bridge = getattr(self, "bridge", None)
        if bridge is not None:
            bridge.stop()
        driver = getattr(self, "driver", None)
        if driver is not None and getattr(self, "opened", False):
            driver.stop()  # the driver's own thread; go_safe steps the knees to the safe state itself
            there = driver.go_safe(timeout_s=1.0)
            st = driver.status()
            if there:
                log.info("%s: stopped in the safe state (%s), pulses %s µs, %d watchdog trips", self.name,
                         self.robot.hardware.servo_safe_state, [round(p, 1) for p in st["pulse_us"]],
                         st["trips"])
            else:
                log.warning("%s: stopped before reaching the safe state (%s): pulses %s µs%s", self.name,
                            self.robot.hardware.servo_safe_state, [round(p, 1) for p in st["pulse_us"]],
                            f", PWM error: {st['pwm_error_what']}" if st["pwm_error"] else "")


def main(argv: Any = None) -> int:
    return ServoDriverNode.main(argv)


if __name__ == "__main__":
    sys.exit(main())
