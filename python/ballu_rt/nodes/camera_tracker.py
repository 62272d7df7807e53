"""The camera tracker node: BALLU2's off-board state source of §4.5.2 — an RGB-D camera watching three LEDs,
a constant-acceleration Kalman filter per LED — writing ``state`` (``robot_state``, source camera tracker).

Each step (the rig's ``filter.rate_hz``, 100 Hz, unless ``--rate-hz``/the launch file says otherwise) predicts
the filters to the step's time and writes ``state``. When a frame is due (the rig's ``camera.frame_rate_hz``,
60 Hz: frame k at k/60 s), the step first captures one: in simulation the tracker renders it itself, with
MuJoCo, from the bridge's ``sim_qpos`` of that tick, in the model ``sim_info`` names plus the rig's LEDs and
camera (``ballu_rt.sim.camera``), stamped with that tick's time. Why not frames on the bus: one 848×480 RGB-D
frame is 2 MB (rgb 1.2 MB + depth 1.6 MB as float32) — 120 MB/s at 60 Hz through a ring sized for every
reader to keep up, and a record type per resolution in channels.yaml — while ``sim_qpos`` (264 B) is
published anyway; rendering here also keeps the bridge's step time (and so every other launch file) as it is.
A RealSense source would plug in the same place (``ballu_rt.estimation.camera.frames.FrameSource``).

The knee command in force (``knee_bent_cmd``, ``knee_bent_s``) comes from ``knee_cmd`` when that role is
connected. In lockstep the controller must read this node's state of the same tick: give it
``--tick-after camera_tracker`` (config/sim-camera.yaml).

Ports: reads ``sim_qpos``, ``sim_info`` (the simulated camera's input), ``knee_cmd``; writes ``state``.

    python -m ballu_rt.nodes.camera_tracker -n sim --clock sim --rig ballu2-d435i
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
import time
from typing import Any

from ballu_rt.config.cli_options import add_seed
from ballu_rt.errors import BalluError
from ballu_rt.node.node import Node, Tick
from ballu_rt.node.ports import Port, Ports

log = logging.getLogger("ballu_rt.node")


class SimulatedCamera:
    """The frame source in simulation (``FrameSource``): the bridge's newest ``sim_qpos``, rendered."""

    def __init__(self, camera: Any, qpos_reader: Any) -> None:
        self.camera, self.qpos = camera, qpos_reader
        self.intrinsics = camera.intrinsics

    def capture(self, t_ns: int) -> Any:
        batch = self.qpos.read_new()
        if not len(batch.records):
            return None  # nothing new from the simulator: no frame
        r = batch.records[-1]
        if int(r["sim_time_ns"]) > t_ns:
            return None
        return self.camera.render(r["qpos"][:int(r["nq"])], int(r["sim_time_ns"]))


class CameraTrackerNode(Node):
    """Camera LED tracker: renders (in simulation) and tracks the LEDs, writes the state."""

    default_name = "camera_tracker"
    default_rate_hz = None  # the rig's filter.rate_hz
    ports = Ports(reads=(Port("sim_qpos", doc="the simulator's joint positions: what the camera sees"),
                         Port("sim_info", doc="which model the simulator runs"),
                         Port("knee_cmd", False, "the knee command in force, for the state record")),
                  writes=(Port("state", doc="the tracked state (robot_state, source camera tracker)"),))

    @classmethod
    def add_arguments(cls, parser: argparse.ArgumentParser) -> None:
        from ballu_rt.estimation.camera.rig import DEFAULT_RIG

        parser.add_argument("--rig", default=DEFAULT_RIG,
                            help="the camera rig, a name in config/cameras/ or a path "
                                 f"(default {DEFAULT_RIG})")
        add_seed(parser, 0, "the simulated depth noise")
        parser.add_argument("--exact-depth", action="store_true",
                            help="simulated depth without the stereo error, holes or quantisation")

    @classmethod
    def check_arguments(cls, args: argparse.Namespace) -> None:
        # a missing extra (OpenCV, filterpy: offboard; MuJoCo: sim) shows here, not at the first clock tick
        os.environ.setdefault("MUJOCO_GL", "egl")  # before MuJoCo is imported: it picks its GL backend then
        import mujoco  # noqa: F401

        import ballu_rt.estimation.camera.tracker  # noqa: F401
        from ballu_rt.estimation.camera.rig import load_rig

        load_rig(args.rig)

    def setup(self) -> None:
        from ballu_rt.estimation.camera.rig import load_rig
        from ballu_rt.estimation.camera.tracker import CameraTracker
        from ballu_rt.node.timing import LoopStats
        from ballu_rt.state.record import check_record

        self.rig = load_rig(self.args.rig)
        if self.rate_hz is None:  # not given: the rig's filter rate
            self.rate_hz = self.rig.filter.rate_hz
            self.stats = LoopStats(self.rate_hz)
        self.tracker = CameraTracker(self.rig)
        self.out = self.writer("state")
        check_record(self.out.dtype, self.channel("state", "writes"))
        self.record = self.out.new_record()
        self.qpos = self.reader("sim_qpos")
        self.info = self.reader("sim_info", start="oldest")
        self.knee = self.reader("knee_cmd", optional=True, start="oldest")
        self.frame_period_ns = round(1e9 / self.rig.camera.frame_rate_hz)
        self.next_frame_ns: int | None = None
        self.camera: Any = None
        self.knees: Any = None
        self.bent_since_ns: list[int | None] = [None, None]
        self.timing_ns = {"render": 0, "detect": 0, "deproject": 0, "filter": 0}
        self.frames = 0

    def _start_camera(self) -> None:
        """The simulated camera, for the model the bridge runs (sim_info: written before its first tick)."""
        os.environ.setdefault("MUJOCO_GL", "egl")
        from ballu_rt.bus.text import decode_text
        from ballu_rt.nodes.knee_command import KneeCommandMap
        from ballu_rt.robot import load_robot, parse_override
        from ballu_rt.sim.camera import MujocoCamera, camera_model

        sample = self.info.read()
        if sample is None:
            raise BalluError(f"{self.name}: no sim_info on the bus at the first clock tick: the simulated "
                             "camera needs to know which model the simulator runs")
        info = sample.record
        name, mode = decode_text(info["robot"]), decode_text(info["mode"])
        overrides = dict(parse_override(o) for o in decode_text(info["overrides"]).split(";") if o)
        robot = load_robot(name, overrides)
        model = camera_model(robot, mode, self.rig)
        if model.nq != int(info["nq"]):
            raise BalluError(f"{self.name}: the simulator's model has nq = {int(info['nq'])}, the camera's "
                             f"{model.nq}")
        self.camera = MujocoCamera(model, self.rig, seed=self.args.seed, noise=not self.args.exact_depth)
        self.source = SimulatedCamera(self.camera, self.qpos)
        self.knees = KneeCommandMap.from_robot(robot)
        log.info("%s: rig %s, %s %s, frames %g Hz, filter %g Hz", self.name, self.rig.name, name, mode,
                 self.rig.camera.frame_rate_hz, self.rate_hz)

    def _capture(self, t_ns: int) -> None:
        t0 = time.perf_counter_ns()
        frame = self.source.capture(t_ns)
        if frame is None:
            return
        t1 = time.perf_counter_ns()
        blobs = self.tracker.detector.detect(frame)
        t2 = time.perf_counter_ns()
        measured = self.tracker.measure(blobs)
        t3 = time.perf_counter_ns()
        self.tracker.update(measured, frame.t_ns)
        t4 = time.perf_counter_ns()
        for key, dt in zip(self.timing_ns, (t1 - t0, t2 - t1, t3 - t2, t4 - t3), strict=True):
            self.timing_ns[key] += dt
        self.frames += 1

    def _knee_state(self, t_ns: int) -> None:
        if self.knee is None or self.knees is None:
            return
        sample = self.knee.read()
        bent = (0, 0)
        if sample is not None and bool(sample.record["enable"]):
            bent = self.knees.to_binary(sample.record["knee_target_rad"])
        for side in (0, 1):
            if bent[side] and self.bent_since_ns[side] is None:
                self.bent_since_ns[side] = t_ns
            elif not bent[side]:
                self.bent_since_ns[side] = None
        self.record["knee_bent_cmd"] = [bool(b) for b in bent]
        self.record["knee_bent_s"] = [0.0 if s is None else (t_ns - s) * 1e-9 for s in self.bent_since_ns]

    def step(self, tick: Tick) -> None:
        t_ns = tick.sim_time_ns if tick.sim_time_ns >= 0 else tick.wall_ns
        if self.camera is None:
            self._start_camera()
        if self.next_frame_ns is None:
            self.next_frame_ns = t_ns
        if t_ns >= self.next_frame_ns:
            self._capture(t_ns)
            behind = (t_ns - self.next_frame_ns) // self.frame_period_ns + 1
            self.next_frame_ns += behind * self.frame_period_ns
        self.tracker.fill_record(self.record, t_ns)
        self._knee_state(t_ns)
        self.out.write(self.record)

    def teardown(self) -> None:
        if self.frames:
            per = {k: v / self.frames * 1e-6 for k, v in self.timing_ns.items()}
            log.info("%s: %d frames; per frame: render %.1f ms, detect %.2f ms, deproject %.3f ms, "
                     "filter %.3f ms", self.name, self.frames, per["render"], per["detect"], per["deproject"],
                     per["filter"])
        if self.camera is not None:
            self.camera.close()


def main(argv: Any = None) -> int:
    return CameraTrackerNode.main(argv)


if __name__ == "__main__":
    sys.exit(main())
