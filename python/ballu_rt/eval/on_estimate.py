"""Walking on the on-board estimate: MuJoCo's BALLU, its simulated sensors (``ballu_rt.sim.sensors``, with the
robot file's noise and bias) and the on-board estimator in one process, the controller fed the estimate.

Per control period (10 ms): the sensors are read (one IMU and one encoder sample per period, the two ToF
ranges every ``tof_every`` periods: the bridge's ``--tof-every``); the estimator takes them and writes a
``robot_state``; the controller gets that record's observation (``ballu_rt.state.record.observation_dict``),
or the truth's with ``on="truth"`` (``StateFromEstimator``: also what ``ballu-rt eval``'s runs "on the
on-board estimate" use); then the simulator steps with the command. The truth's
trace is what the walk is measured on (``ballu_rt.analysis.metrics.summarize``), and both the truth and the
estimate are kept for the error statistics.

    run = walk_on_estimate("ballu2", controller="data-driven", duration_s=30, seed=0)
    run.summary["mean_forward_speed_after_settle_m_per_s"], run.rms_errors()
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ballu_rt.analysis.metrics import settle_window, summarize
from ballu_rt.bus.table import ChannelTable
from ballu_rt.config.paths import channels_file
from ballu_rt.estimation.onboard import OnboardEstimator
from ballu_rt.state.observation import euler_zyx
from ballu_rt.state.record import RECORD, observation_dict

#: The compared quantities: name → function of a robot_state record.
COMPARED = {
    "pelvis_height_m": lambda r: float(r["pelvis_pos_m"][2]),
    "pitch_rad": lambda r: euler_zyx(*r["pelvis_quat_wxyz"].tolist())[1],
    "forward_velocity_m_per_s": lambda r: float(r["pelvis_vel_m_per_s"][0]),
    "vertical_velocity_m_per_s": lambda r: float(r["pelvis_vel_m_per_s"][2]),
    "foot_x_m": lambda r: float(r["foot_pos_m"][0][0] - r["pelvis_pos_m"][0]),
    "foot_z_m": lambda r: float(r["foot_pos_m"][0][2]),
}
"""foot_x_m: the left foot's x relative to the pelvis (what the controllers use: p_FF,x − p_c,x)."""


def state_dtype() -> np.dtype:
    return ChannelTable.load(channels_file()).record_dtype(RECORD)


@dataclass
class EstimateRun:
    summary: dict[str, Any]
    truth: dict[str, np.ndarray]
    estimate: dict[str, np.ndarray]
    contact_agreement: float
    update_us_per_period: float
    settle_s: float
    time_s: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0))

    def rms_errors(self, after_s: float = 1.0) -> dict[str, float]:
        """RMS of estimate − truth per compared quantity, after ``after_s`` (the filters' start-up)."""
        keep = self.time_s >= after_s
        return {k: float(np.sqrt(np.mean((self.estimate[k][keep] - self.truth[k][keep]) ** 2)))
                for k in COMPARED}


def walk_on_estimate(robot: str = "ballu2", *, controller: str = "data-driven", on: str = "estimate",
                     duration_s: float = 30.0, seed: int = 0, speed_m_per_s: float = 0.18,
                     speed_trim_gain: float = 0.5, tof_every: int = 3, ideal_sensors: bool = False,
                     settle_s: float | None = None, overrides: dict[str, Any] | None = None) -> EstimateRun:
    """One closed-loop walk; the controller on the estimate (``on="estimate"``) or on the truth (the
    estimator then runs beside it, for the errors)."""
    from ballu_rt.control.policy import make_controller
    from ballu_rt.sim.simulator import BalluSim
    from ballu_rt.sim.trace import Trace

    sim = BalluSim(robot, "2d", overrides=overrides)
    ctrl = make_controller(controller, speed_m_per_s=speed_m_per_s, speed_trim_gain=speed_trim_gain,
                           seed=seed)
    obs = sim.reset(seed=seed)
    loop = StateFromEstimator(sim, ctrl, seed=seed, tof_every=tof_every, on=on, ideal_sensors=ideal_sensors)
    rec_t = np.zeros((), loop.record.dtype)
    trace = Trace(mode=sim.mode, robot=sim.robot.name, control_period_s=sim.control_period_s)
    trace.record(sim)
    steps = round(duration_s / sim.control_period_s)
    truth: dict[str, list[float]] = {k: [] for k in COMPARED}
    estimate: dict[str, list[float]] = {k: [] for k in COMPARED}
    times: list[float] = []
    agree = total = 0
    for i in range(steps + 1):
        cmd = loop(sim.time_s, obs)   # the estimate of this instant, and the command from it (or the truth)
        sim.write_state(rec_t, obs=sim.observation_vector(), t_ns=round(sim.time_s * 1e9))
        rec_e = loop.record
        for k, f in COMPARED.items():
            truth[k].append(f(rec_t))
            estimate[k].append(f(rec_e))
        times.append(sim.time_s)
        if rec_e["contact_valid"]:
            agree += int(np.sum(rec_e["foot_contact"] == rec_t["foot_contact"]))
            total += 2
        if i == steps:
            break
        obs = sim.step(cmd)
        trace.record(sim)
    settle, _ = settle_window(duration_s, settle_s)
    summary = summarize(trace.as_dict(), leg_length_m=sim.leg_length_m, mode="2d", settle_s=settle)
    return EstimateRun(summary=summary, truth={k: np.array(v) for k, v in truth.items()},
                       estimate={k: np.array(v) for k, v in estimate.items()},
                       contact_agreement=agree / total if total else math.nan,
                       update_us_per_period=loop.spent_ns / loop.calls / 1e3, settle_s=settle,
                       time_s=np.array(times))


class StateFromEstimator:
    """A controller wrapper for ``ballu_rt.sim.walk.simulate``: each call reads the simulated sensors from
    ``sim.data`` (the instant the controller is asked about), runs the on-board estimator on them and hands
    the controller the estimate's observation instead of the simulator's truth (``on="truth"``: the truth,
    the estimator beside it). ``impl`` and ``name`` are the wrapped controller's
    (``ballu_rt.eval.experiments`` reads the data-driven controller's decisions); ``spent_ns`` the
    estimator's CPU time."""

    def __init__(self, sim: Any, controller: Any, *, seed: int, tof_every: int = 3, on: str = "estimate",
                 ideal_sensors: bool = False) -> None:
        from ballu_rt.sim.sensors import SensorSuite

        if on not in ("estimate", "truth"):
            raise ValueError(f"on must be 'estimate' or 'truth', got {on!r}")
        self.sim, self.controller, self.tof_every, self.on = sim, controller, tof_every, on
        self.sensors = SensorSuite.from_robot(sim.robot, sim.model, seed=seed, ideal=ideal_sensors)
        self.spent_ns = 0
        self.estimator = OnboardEstimator.from_robot(sim.robot)
        self.record = np.zeros((), state_dtype())
        self.calls = 0
        self.cmd = (0, 0)
        self.name = getattr(controller, "name", "controller")
        self.impl = getattr(controller, "impl", None)

    def __call__(self, t_s: float, obs: Any) -> tuple[int, int]:
        sim, est = self.sim, self.estimator
        t_ns = round(sim.time_s * 1e9)
        imu, enc = self.sensors.imu(sim.data), self.sensors.encoders(sim.data)
        tof = self.sensors.tof(sim.data) if self.calls % self.tof_every == 0 else None
        t0 = time.process_time_ns()
        est.knee_command(t_ns, bool(self.cmd[0]), bool(self.cmd[1]))
        est.imu(t_ns, imu.accel_m_per_s2, imu.gyro_rad_per_s)
        est.encoders(t_ns, enc.angle_rad, enc.valid)
        if tof is not None:
            for sensor in (0, 1):
                est.tof(t_ns, sensor, int(tof.status[sensor]), float(tof.range_m[sensor]))
        est.write(self.record, t_ns)
        self.spent_ns += time.process_time_ns() - t0
        self.calls += 1
        self.cmd = self.controller(t_s, observation_dict(self.record) if self.on == "estimate" else obs)
        return self.cmd
