"""The estimator node: the on-board state estimator (``ballu_rt.estimation.onboard``, §2.3.4) on the bus.

Each step (the launch file's ``rate_hz``, the control rate) takes every new sample of ``imu``, ``tof`` and
``joint_enc`` (the sensor poller's streams, or the simulator bridge's), in time order, and the knee command
in force (``knee_cmd``, optional: the record carries it), and writes one ``robot_state`` record on ``state``
with ``source`` = on-board estimator. A group whose inputs are stale is written invalid
(``estimator.stale_after_periods`` of the input's sample period, from the robot file); the node says on its
stderr (and, through the supervisor, in ``events``) when an input goes stale and when it is back. Samples
lost from a stream ring (the node fell behind) are counted and reported the same way.

Ports: reads ``imu``, ``tof``, ``joint_enc``, ``knee_cmd``; writes ``state``.

    python -m ballu_rt.nodes.estimator -n robot --robot ballu3 --rate-hz 100
"""

from __future__ import annotations

import argparse
import sys
import time
from typing import Any

from ballu_rt.config.cli_options import add_robot, add_set
from ballu_rt.node.node import Node, Tick
from ballu_rt.node.ports import Port, Ports
from ballu_rt.robot import DEFAULT_ROBOT


class EstimatorNode(Node):
    """imu, tof, joint_enc (+ knee_cmd) → state."""

    default_name = "estimator"
    default_rate_hz = 100.0
    ports = Ports(reads=(Port("imu", doc="ISM330DHCX samples"),
                         Port("tof", False, "VL53L0X ranges"),
                         Port("joint_enc", False, "AM4096 angles"),
                         Port("knee_cmd", False, "the knee command in force")),
                  writes=(Port("state", doc="the estimated state (robot_state record)"),))

    @classmethod
    def add_arguments(cls, parser: argparse.ArgumentParser) -> None:
        add_robot(parser, DEFAULT_ROBOT,
                  what=", for the sensor mounts, leg lengths and the estimator's tuning")
        add_set(parser)

    @classmethod
    def check_arguments(cls, args: argparse.Namespace) -> None:
        from ballu_rt.robot import load_robot

        load_robot(args.robot, dict(args.set))

    def setup(self) -> None:
        from ballu_rt.estimation.onboard import OnboardEstimator
        from ballu_rt.nodes.knee_command import KneeCommandMap
        from ballu_rt.robot import load_robot
        from ballu_rt.state.record import check_record

        robot = load_robot(self.args.robot, dict(self.args.set))
        self.estimator = OnboardEstimator.from_robot(robot)
        self.knees = KneeCommandMap.from_robot(robot)
        self.imu = self.reader("imu")
        self.tof = self.reader("tof", optional=True)
        self.enc = self.reader("joint_enc", optional=True)
        self.cmd = self.reader("knee_cmd", optional=True, start="oldest")
        self.out = self.writer("state")
        check_record(self.out.dtype, self.channel("state", "writes"))
        self.record = self.out.new_record()
        self.stale: dict[str, bool] = {}
        self.lost = 0

    def _batch(self, reader: Any) -> Any:
        if reader is None:
            return None
        batch = reader.read_new()
        if batch is not None and batch.lost:
            self.lost += int(batch.lost)
            self._say(f"{batch.lost} samples lost from {reader.channel!r} (behind the writer)")
        return batch

    def _say(self, text: str) -> None:
        from ballu_rt.nodes.events import warn

        warn(self.name, self.bus.namespace, text)

    def step(self, tick: Tick) -> None:
        est = self.estimator
        now_ns = tick.sim_time_ns if tick.sim_time_ns >= 0 else time.monotonic_ns()
        if self.cmd is not None:
            sample = self.cmd.read_new()
            if sample is not None:
                r = sample.record
                left, right = self.knees.to_binary(r["knee_target_rad"]) if bool(r["enable"]) else (0, 0)
                est.knee_command(int(r["t_ns"]), bool(left), bool(right))
        # Each stream's new samples in order, the IMU first: it moves the filters' time, the encoders and the
        # ToF are applied at it (their samples are at most one period apart). Columns as Python lists: one
        # conversion per batch instead of a field access per record.
        batch = self._batch(self.imu)
        if batch is not None and len(batch.records):
            r = batch.records
            for t_ns, acc, gyro in zip(r["t_ns"].tolist(), r["accel_m_per_s2"].tolist(),
                                       r["gyro_rad_per_s"].tolist(), strict=True):
                est.imu(t_ns, acc, gyro)
        batch = self._batch(self.enc)
        if batch is not None and len(batch.records):
            r = batch.records
            for t_ns, angle, valid in zip(r["t_ns"].tolist(), r["angle_rad"], r["valid"], strict=True):
                est.encoders(t_ns, angle, valid)
        batch = self._batch(self.tof)
        if batch is not None and len(batch.records):
            r = batch.records
            for t_ns, sensor, status, range_m in zip(r["t_ns"].tolist(), r["sensor"].tolist(),
                                                     r["range_status"].tolist(), r["range_m"].tolist(),
                                                     strict=True):
                est.tof(t_ns, sensor, status, range_m)
        if est.t_ns < 0:
            return   # no IMU sample yet: nothing to say
        est.write(self.record, now_ns)
        self.out.write(self.record)
        self._report(est.health(now_ns))

    def _report(self, stale: dict[str, bool]) -> None:
        for name, is_stale in stale.items():
            if name not in self.stale:
                if is_stale and name != "imu":
                    self._say(f"no {name} samples yet")
            elif is_stale != self.stale[name]:
                self._say(f"{name} " + ("stale: its group is invalid" if is_stale else "back"))
            self.stale[name] = is_stale


def main(argv: Any = None) -> int:
    return EstimatorNode.main(argv)


if __name__ == "__main__":
    sys.exit(main())
