"""The simulator bridge: MuJoCo's BALLU on the bus, standing in for the sensor poller and the servo driver.

Per control period (``--control-period-s``, 10 ms as in the dissertation's data) it applies the latest
``knee_cmd``, advances ``BalluSim`` and publishes, in this order: the simulated sensors (``imu``,
``joint_enc``, ``tof`` every ``--tof-every`` periods: the physical values of ``ballu_rt.sim.sensors`` with
the robot file's noise, bias and quantisation, drawn from ``--seed``; ``--ideal-sensors`` for exact ones), the
ground truth (``sim_truth``, a ``robot_state``
record, see ``ballu_rt.state``; the same record on ``state`` when the launch file connects that role: the
bridge is then a perfect estimator), what only a simulator knows (``sim_forces``), the joint positions for
replay (``sim_qpos``; ``sim_info`` once at the start says which model), and last the ``clock``. A node that
sees the clock tick therefore finds every record of that tick already on the bus. Records' ``t_ns`` fields
carry simulated time (the clock's time base); the bus's publish stamps stay monotonic.

Ports (``ballu_rt.node.ports``): reads ``knee_cmd`` or ``servo_cmd``; writes ``clock`` and, each when
connected, ``imu``, ``joint_enc``, ``tof``, ``hil_sensors``, ``sim_truth``, ``state``, ``sim_forces``,
``sim_qpos``, ``sim_info``.

Hardware in the loop (config/hil.yaml): the bridge writes what the sensors sense as physical quantities on
``hil_sensors`` (the same ``ballu_rt.sim.sensors`` values, every control period), which the sensor poller's
emulated chips turn into register bytes for the real drivers; and with the ``servo_cmd`` role connected it
``--servo-input servo_cmd`` drives the simulated servos from the pulse widths the servo driver sends (through
the robot file's servo calibration: ``ballu_rt.hw.pulse_to_binary``) instead of from ``knee_cmd``.

Two modes:
- ``--lockstep`` (default): as fast as possible, deterministically. After publishing tick ``t`` the
  bridge waits until every node of ``--lockstep-with`` has acknowledged ``t`` (its heartbeat's
  ``sim_time_ns``), then reads ``knee_cmd``: the command computed from the state at ``t`` is applied over
  ``[t, t + period)``, exactly as ``ballu_rt.sim.walk.simulate`` does in one process. A partner that does
  not acknowledge within ``--partner-timeout-s`` gets a warning naming it; then ``--on-partner-timeout
  wait`` keeps waiting (the supervisor restarts it; the run goes on when it is back) and ``hold`` goes on
  with the last command.
- ``--realtime``: a fixed-rate loop on wall time at ``--real-time-factor`` × real time; nobody is waited for.

The run ends after ``--duration`` simulated seconds (or ``$BALLU_DURATION_S``, set by ``ballu-rt up
--duration`` for ``clock: sim`` launch files), with exit status 0.
"""

from __future__ import annotations

import argparse
import logging
import math
import os
import sys
import time
from typing import Any

import numpy as np

from ballu_rt.bus.text import encode_text
from ballu_rt.config.cli_options import add_duration, add_robot, add_seed, add_set
from ballu_rt.config.cli_types import positive_float, positive_int
from ballu_rt.errors import BalluError
from ballu_rt.node import heartbeat as hb
from ballu_rt.node.node import Node, NodeStop, Tick, TickPartner
from ballu_rt.node.ports import Port, Ports
from ballu_rt.robot import DEFAULT_ROBOT
from ballu_rt.state.observation import FIELD_INDEX

log = logging.getLogger("ballu_rt.node")

IMU_STATUS_ALL_READY = 0b111  # STATUS_REG: XLDA, GDA, TDA (a new sample of everything at each read)


class SimBridgeNode(Node):
    """MuJoCo simulator on the bus: applies knee_cmd, publishes sensors, ground truth and the clock."""

    default_name = "sim_bridge"
    default_clock = "wall"
    ports = Ports(
        reads=(Port("knee_cmd", False, "the knee targets applied to the simulated servos"),
               Port("servo_cmd", False, "HIL: the servo driver's pulses, applied instead of knee_cmd")),
        writes=(Port("clock", doc="simulated time: every other node steps on it"),
                Port("imu", False, "simulated ISM330DHCX samples"),
                Port("joint_enc", False, "simulated AM4096 encoder samples"),
                Port("tof", False, "simulated VL53L0X ranges"),
                Port("hil_sensors", False, "HIL: the sensed physical quantities, for emulated chips"),
                Port("sim_truth", False, "the ground truth (robot_state)"),
                Port("state", False, "the ground truth again, as a perfect estimator"),
                Port("sim_forces", False, "foot normal forces and drag"),
                Port("sim_qpos", False, "joint positions, to replay the run"),
                Port("sim_info", False, "which model runs, once")))

    @classmethod
    def add_arguments(cls, parser: argparse.ArgumentParser) -> None:
        from ballu_rt.sim.simulator import DEFAULT_CONTROL_PERIOD_S

        add_robot(parser, DEFAULT_ROBOT)
        parser.add_argument("--mode", choices=("2d", "3d"), default="2d")
        add_seed(parser, None, "a random start state, and the sensors' noise (default: the nominal standing "
                               "start, noise from seed 0)")
        add_set(parser)
        parser.add_argument("--control-period-s", type=positive_float, default=DEFAULT_CONTROL_PERIOD_S)
        mode = parser.add_mutually_exclusive_group()
        mode.add_argument("--lockstep", dest="realtime", action="store_false", default=False,
                          help="as fast as the partners allow, deterministic (default)")
        mode.add_argument("--realtime", dest="realtime", action="store_true",
                          help="paced by the wall clock")
        parser.add_argument("--real-time-factor", type=positive_float, default=1.0,
                            help="with --realtime: simulated seconds per wall second")
        parser.add_argument("--lockstep-with", default=os.environ.get("BALLU_LOCKSTEP_WITH", ""),
                            metavar="NODE[,NODE]",
                            help="nodes whose heartbeat must acknowledge each tick before the next one "
                                 "(default: $BALLU_LOCKSTEP_WITH, set by the supervisor from the launch "
                                 "file's lockstep_with)")
        parser.add_argument("--partner-timeout-s", type=positive_float, default=2.0)
        parser.add_argument("--on-partner-timeout", choices=("wait", "hold"), default="wait",
                            help="wait: keep waiting for a silent partner; hold: go on with the last command")
        add_duration(parser, None, "stop after this much simulated time",
                     default_text="default: $BALLU_DURATION_S, else run until stopped")
        parser.add_argument("--tof-every", type=positive_int, default=3, metavar="N",
                            help="publish ToF ranges every N control periods (default 3: 33 Hz)")
        parser.add_argument("--servo-input", choices=("knee_cmd", "servo_cmd"), default="knee_cmd",
                            help="what moves the simulated servos: the controller's knee targets (default), "
                                 "or (HIL) the pulses the servo driver sends")
        parser.add_argument("--ideal-sensors", action="store_true",
                            help="exact sensor values: no noise, bias, offsets, quantisation or saturation "
                                 "(ballu_rt.sim.sensors)")

    # -- setup ----------------------------------------------------------------------------------------------
    @classmethod
    def check_arguments(cls, args: argparse.Namespace) -> None:
        import ballu_rt.sim.simulator  # noqa: F401 - MuJoCo: a missing extra shows here, not mid-run
        from ballu_rt.robot import load_robot

        load_robot(args.robot, dict(args.set))

    def setup(self) -> None:
        from ballu_rt.robot import load_robot
        from ballu_rt.sim.simulator import BalluSim

        a = self.args
        robot = load_robot(a.robot, dict(a.set))
        self.sim = BalluSim(robot, a.mode, control_period_s=a.control_period_s)
        self.period_ns = round(self.sim.control_period_s * 1e9)
        from ballu_rt.nodes.knee_command import KneeCommandMap

        self.knees = KneeCommandMap.from_robot(robot)
        duration = a.duration
        if duration is None and os.environ.get("BALLU_DURATION_S"):
            try:  # set by `ballu-rt up --duration` (checked there): checked again like --duration
                duration = positive_float(os.environ["BALLU_DURATION_S"])
            except argparse.ArgumentTypeError as err:
                raise BalluError(f"$BALLU_DURATION_S: {err}") from None
        self.end_ns = round(duration * 1e9) if duration is not None else None
        self.servo_reader = self.reader("servo_cmd") if a.servo_input == "servo_cmd" else None
        self.cmd_reader = self.reader("knee_cmd") if a.servo_input == "knee_cmd" else None
        if self.servo_reader is not None:
            from ballu_rt import hw

            self._calibrations = hw.servo_calibrations(robot)
            self._robot = robot
        self.cmd = (0, 0)
        self.out = {role: self.writer(role) for role in self.wiring.writes}
        self.rec = {role: w.new_record() for role, w in self.out.items()}
        from ballu_rt.sim.sensors import SensorSuite

        # The sensors' noise is drawn from the run's seed: a lockstep run stays reproducible.
        self.sensors = SensorSuite.from_robot(robot, self.sim.model, seed=0 if a.seed is None else a.seed,
                                              ideal=a.ideal_sensors)
        self.partners = [TickPartner(self.bus, n, a.partner_timeout_s)
                         for n in a.lockstep_with.split(",") if n]
        self.tick = 0
        self._absent: set[str] = set()
        self._rtf_wall_ns = time.monotonic_ns()
        self._rtf_sim_ns = 0
        self.rtf = 0.0
        self.sim.reset(seed=a.seed)
        self._obs = np.zeros(len(FIELD_INDEX))
        room = self.rec["sim_qpos"]["qpos"].shape[0] if "sim_qpos" in self.out else 0
        if "sim_qpos" in self.out and self.sim.model.nq > room:
            raise BalluError(f"channel 'sim_qpos' holds {room} joint positions, the model has "
                             f"{self.sim.model.nq}")
        if "sim_info" in self.out:
            r = self.rec["sim_info"]
            overrides = ";".join(f"{k}={v}" for k, v in a.set)
            for key, text in (("robot", a.robot), ("overrides", overrides), ("mode", a.mode)):
                r[key] = encode_text(text, r[key].shape[0], what=f"sim_info.{key}")
            r["seed"] = -1 if a.seed is None else a.seed
            r["control_period_s"] = self.sim.control_period_s
            r["nq"] = self.sim.model.nq
            self.out["sim_info"].write(r)
        log.info("%s: %s %s, seed %s, %s, control period %.0f ms", self.name, robot.name, a.mode, a.seed,
                 "real time" if a.realtime else f"lockstep with {a.lockstep_with or 'nobody'}",
                 self.sim.control_period_s * 1e3)

    # -- publishing -----------------------------------------------------------------------------------------
    def publish(self) -> None:
        """Every channel of the current instant; the clock last."""
        sim, d, m = self.sim, self.sim.data, self.sim.model
        t_ns = round(sim.time_s * 1e9)
        obs = self._obs
        obs[:] = sim.observation_vector()
        if "imu" in self.out:
            imu = self.sensors.imu(d)
            self._write("imu", t_ns=t_ns, accel_m_per_s2=imu.accel_m_per_s2,
                        gyro_rad_per_s=imu.gyro_rad_per_s, temp_c=imu.temp_c, status=IMU_STATUS_ALL_READY)
        if "joint_enc" in self.out:
            enc = self.sensors.encoders(d)
            self._write("joint_enc", t_ns=t_ns, angle_rad=enc.angle_rad, valid=enc.valid)
        if "tof" in self.out and self.tick % max(1, self.args.tof_every) == 0:
            tof = self.sensors.tof(d)
            for sensor in (0, 1):
                self._write("tof", t_ns=t_ns, sensor=sensor, range_status=tof.status[sensor],
                            range_m=tof.range_m[sensor])
        if "hil_sensors" in self.out:
            imu, enc, tof = self.sensors.imu(d), self.sensors.encoders(d), self.sensors.tof(d)
            self._write("hil_sensors", sim_time_ns=t_ns, specific_force_m_per_s2=imu.accel_m_per_s2,
                        angular_rate_rad_per_s=imu.gyro_rad_per_s, temp_c=imu.temp_c, tof_range_m=tof.range_m,
                        tof_status=tof.status, joint_angle_rad=enc.angle_rad,
                        magnet_too_far=enc.magnet_too_far,
                        magnet_too_close=enc.magnet_too_close)
        truth = None
        for role in ("sim_truth", "state"):
            if role in self.out:
                r = self.rec[role]
                if truth is not None and truth.dtype == r.dtype:
                    r[...] = truth
                else:
                    truth = sim.write_state(r, obs, t_ns=t_ns)
                self.out[role].write(r)
        if "sim_forces" in self.out:
            self._write("sim_forces", sim_time_ns=t_ns, foot_normal_force_n=sim.foot_normal_forces_n(),
                        drag_force_n=sim.drag_force_n())
        now = time.monotonic_ns()
        if now - self._rtf_wall_ns >= 500_000_000:
            self.rtf = (t_ns - self._rtf_sim_ns) / (now - self._rtf_wall_ns)
            self._rtf_wall_ns, self._rtf_sim_ns = now, t_ns
        if "sim_qpos" in self.out:
            self.rec["sim_qpos"]["qpos"][:m.nq] = d.qpos
            self._write("sim_qpos", sim_time_ns=t_ns, nq=m.nq)
        self._write("clock", sim_time_ns=t_ns, step=self.tick, real_time_factor=self.rtf)
        self.sim_time_ns = t_ns

    def _write(self, role: str, **fields: Any) -> None:
        """Set ``fields`` of the role's record (the others keep their values) and publish it."""
        r = self.rec[role]
        for name, value in fields.items():
            r[name] = value
        self.out[role].write(r)

    def read_command(self) -> tuple[int, int]:
        if self.servo_reader is not None:
            from ballu_rt import hw

            servo = self.servo_reader.read()
            if servo is not None:
                r = servo.record
                self.cmd = hw.pulse_to_binary(self._robot, r["pulse_us"], bool(r["enabled"]),
                                              self._calibrations)
            return self.cmd
        assert self.cmd_reader is not None
        sample = self.cmd_reader.read()
        if sample is not None and bool(sample.record["enable"]):
            self.cmd = self.knees.to_binary(sample.record["knee_target_rad"])
        elif sample is not None:
            self.cmd = (0, 0)  # servos limp: the springs straighten the knees
        return self.cmd

    def advance(self) -> None:
        self.sim.step(self.read_command())
        self.tick += 1
        if not all(math.isfinite(v) for v in self.sim.data.qpos):
            raise BalluError(f"the simulation diverged at t = {self.sim.time_s:.3f} s (NaN in the state)")

    def done(self) -> bool:
        return self.end_ns is not None and self.sim_time_ns >= self.end_ns

    # -- loops ----------------------------------------------------------------------------------------------
    def step(self, tick: Tick) -> None:
        """Real-time mode: one control period per loop."""
        if self.done():
            raise NodeStop(f"reached {self.end_ns * 1e-9:g} simulated seconds")
        self.advance()
        self.publish()

    def run(self) -> None:
        if self.args.realtime:
            self.publish()  # tick 0: the start state
            self.run_fixed_rate(self.args.real_time_factor / self.sim.control_period_s, "wall")
            return
        self._hb_state = hb.RUNNING
        self.heartbeat(force=True)
        self._wait_for_partners_to_start()
        self.publish()  # tick 0, once every partner listens
        while not self.stopping:
            self._wait_for_acks()
            if self.stopping or self.done():
                break
            t0 = time.monotonic_ns()
            self.advance()
            self.publish()
            end = time.monotonic_ns()
            self.stats.record(0, end - t0, end)
            self.heartbeat(force=True)
        # Stopping (duration reached or SIGTERM): let the partners finish the last published tick, so that the
        # log holds every record of every tick (the supervisor stops the bridge first, its partners after).
        for p in self.partners:
            if p.name not in self._absent:
                p.wait_for(self.sim_time_ns, self, even_if_stopping=True)
        if self.done():
            raise NodeStop(f"reached {self.end_ns * 1e-9:g} simulated seconds")

    def _wait_for_partners_to_start(self) -> None:
        """Before tick 0: every partner must be running (its readers open), or it would miss records."""
        for p in self.partners:
            warned = False
            while not self.stopping and p.alive_pid() is None:
                if not warned:
                    log.info("%s: waiting for %s to start", self.name, p.name)
                    warned = True
                p.reader.wait(timeout_s=0.1)
                self.heartbeat()

    def _wait_for_acks(self) -> None:
        for p in self.partners:
            if p.name in self._absent:
                if p.alive_pid() is None:
                    continue  # still gone: hold on without it
                log.info("%s: %s is back: waiting for it again", self.name, p.name)
                self._absent.discard(p.name)
            while not self.stopping and not p.wait_for(self.sim_time_ns, self):
                if self.args.on_partner_timeout == "hold":
                    log.warning("%s: going on without %s (holding the last command %s)", self.name, p.name,
                                self.cmd)
                    self._absent.add(p.name)
                    break


def main(argv: Any = None) -> int:
    return SimBridgeNode.main(argv)


if __name__ == "__main__":
    sys.exit(main())
