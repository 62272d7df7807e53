"""The on-board state estimator, measured, written as JSON (`ballu-rt bench estimation --out FILE`).

    .venv/bin/python benchmarks/estimation/run.py --out benchmarks/results/estimation.json [--quick] [-q]

- update cost: µs of CPU per IMU sample (``OnboardEstimator.imu``: the complementary filter, the Kalman
  filter's predict and accelerometer update) and per control period (one IMU and one encoder sample, the ToF
  pair every third period, contacts, odometry and the record: what the node does each 10 ms), in CPU time
  (``time.process_time_ns``) over a walk's real sensor sequence; and the Raspberry Pi Zero 2 W estimate with
  the hw bench's scaling (benchmarks/hw/run.py: this machine's 7-Zip single-thread MIPS against the Zero 2 W's
  835): the fraction of one Pi core at 100 Hz;
- RMS errors of the estimate against the simulator's truth (pelvis height, pitch, forward and vertical
  velocity, foot x relative to the pelvis, foot height) and the contact agreement, over walks with the
  sensors' noise and bias of the robot file (``ballu_rt.eval.on_estimate``);
- walking on the estimate vs on the truth, same seeds: speed after the settle window, pelvis height band,
  sink-downs, for the data-driven controller (the shipped model, 0.18 m/s, speed trim 0.5 as in
  config/hil-data-driven.yaml) and the pattern generator.

Goal (issue 14): on the estimate ≥ 90 % of the speed on truth, no sink-down, the estimator < 2 % of one Pi
core.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

REPO = Path(__file__).resolve().parents[2]


def _hw_bench() -> Any:
    """benchmarks/hw/run.py as a module: its Pi Zero 2 W scaling is reused, not copied."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("ballu_bench_hw_run", REPO / "benchmarks" / "hw" / "run.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module

GOAL_SPEED_FRACTION = 0.9
GOAL_PI_CORE_FRACTION = 0.02
CONTROL_RATE_HZ = 100.0


def imu_cost_us(samples: int) -> float:
    """CPU µs per ``OnboardEstimator.imu`` call, on a walk's IMU sequence (noise on)."""
    from ballu_rt.control.policy import make_controller
    from ballu_rt.estimation.onboard import OnboardEstimator
    from ballu_rt.sim.sensors import SensorSuite
    from ballu_rt.sim.simulator import BalluSim

    sim = BalluSim("ballu2", "2d")
    obs = sim.reset(seed=0)
    suite = SensorSuite.from_robot(sim.robot, sim.model, seed=0)
    ctrl = make_controller("pattern")
    seq = []
    for _ in range(samples):
        imu = suite.imu(sim.data)
        seq.append((round(sim.time_s * 1e9), imu.accel_m_per_s2.copy(), imu.gyro_rad_per_s.copy()))
        obs = sim.step(ctrl(sim.time_s, obs))
    est = OnboardEstimator.from_robot(sim.robot)
    t0 = time.process_time_ns()
    for t_ns, acc, gyro in seq:
        est.imu(t_ns, acc, gyro)
    return (time.process_time_ns() - t0) / samples / 1e3


def walk_row(run: Any) -> dict[str, Any]:
    s = run.summary
    return {"speed_after_settle_m_per_s": s["mean_forward_speed_after_settle_m_per_s"],
            "pelvis_height_after_settle_m": s["pelvis_height_after_settle_m"],
            "sink_down_events": s["sink_down_events"], "distance_m": s["distance_m"]}


def build_parser() -> argparse.ArgumentParser:
    from ballu_rt.config.cli_options import add_out, add_quiet

    parser = argparse.ArgumentParser(prog="benchmarks/estimation/run.py", description=__doc__.splitlines()[0])
    add_out(parser, "the results to FILE (JSON)", kind="FILE",
            default=REPO / "benchmarks" / "results" / "estimation.json")
    parser.add_argument("--quick", action="store_true", help="one seed, 20 s walks (about 30 s)")
    add_quiet(parser)
    return parser


def main(argv: list[str] | None = None) -> int:
    a = build_parser().parse_args(argv)
    from ballu_rt.eval.on_estimate import walk_on_estimate

    seeds = [0] if a.quick else [0, 1, 2]
    duration_s = 20.0 if a.quick else 40.0
    controllers = {"data-driven": {"controller": "data-driven", "speed_m_per_s": 0.18,
                                   "speed_trim_gain": 0.5},
                   "pattern": {"controller": "pattern"}}
    runs: dict[str, dict[str, list[Any]]] = {c: {"truth": [], "estimate": []} for c in controllers}
    bar = tqdm(total=len(seeds) * len(controllers) * 2, desc="walks", unit="walk", disable=a.quiet)
    for name, kw in controllers.items():
        for seed in seeds:
            for on in ("truth", "estimate"):
                runs[name][on].append(walk_on_estimate("ballu2", on=on, duration_s=duration_s, seed=seed,
                                                       **kw))
                bar.update(1)
    bar.close()
    per_imu_us = imu_cost_us(2000 if a.quick else 6000)
    period_us = float(np.median([r.update_us_per_period for c in runs.values() for r in c["estimate"]]))
    hw_bench = _hw_bench()
    mips = hw_bench.seven_zip_mips()
    factor = mips / hw_bench.ZERO2W_7ZIP_MIPS_1CORE if mips else None
    core_here = period_us * 1e-6 * CONTROL_RATE_HZ
    walking: dict[str, Any] = {}
    for name, both in runs.items():
        truth = [walk_row(r) for r in both["truth"]]
        est = [walk_row(r) for r in both["estimate"]]
        v_t = float(np.mean([r["speed_after_settle_m_per_s"] for r in truth]))
        v_e = float(np.mean([r["speed_after_settle_m_per_s"] for r in est]))
        walking[name] = {"seeds": seeds, "on_truth": truth, "on_estimate": est,
                         "mean_speed_on_truth_m_per_s": v_t, "mean_speed_on_estimate_m_per_s": v_e,
                         "speed_fraction": v_e / v_t if v_t else None,
                         "sink_downs_on_estimate": sum(r["sink_down_events"] for r in est),
                         "sink_downs_on_truth": sum(r["sink_down_events"] for r in truth)}
    errors = {}
    for name, both in runs.items():
        per_run = [r.rms_errors() for r in both["estimate"]]
        errors[name] = {k: float(np.sqrt(np.mean([e[k] ** 2 for e in per_run]))) for k in per_run[0]}
        errors[name]["contact_agreement"] = float(np.mean([r.contact_agreement for r in both["estimate"]]))
    dd = walking["data-driven"]
    result = {
        "machine": {"platform": platform.platform(), "cpu": platform.processor() or platform.machine(),
                    "python": platform.python_version()},
        "setup": {"robot": "ballu2", "mode": "2d", "duration_s": duration_s, "settle_s": 12.0,
                  "sensors": "ballu_rt.sim.sensors with the robot file's noise, bias, quantisation; IMU and "
                             "encoders every 10 ms, ToF every 30 ms (in process: ballu_rt.eval.on_estimate)",
                  "errors_after_s": 1.0},
        "cost": {"us_per_imu_sample": per_imu_us, "us_per_control_period": period_us,
                 "control_rate_hz": CONTROL_RATE_HZ, "fraction_of_one_core_here": core_here},
        "pi_zero_2w_estimate": {
            "assumption": "CPU time scales with single-thread 7-Zip MIPS: this machine (7z b -mmt1) vs the "
                          "Zero 2 W's 835 (benchmarks/hw/run.py)",
            "this_machine_7zip_mips_1core": mips, "slowdown": factor,
            "us_per_control_period": period_us * factor if factor else None,
            "fraction_of_one_core": core_here * factor if factor else None,
            "goal": GOAL_PI_CORE_FRACTION},
        "rms_errors_vs_truth": errors,
        "walking_on_estimate_vs_truth": walking,
        "goals": {"speed_fraction_data_driven": dd["speed_fraction"],
                  "speed_goal_met": bool(dd["speed_fraction"]
                                         and dd["speed_fraction"] >= GOAL_SPEED_FRACTION),
                  "no_sink_down": dd["sink_downs_on_estimate"] == 0,
                  "cpu_goal_met": bool(factor and core_here * factor < GOAL_PI_CORE_FRACTION)},
    }
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(json.dumps(result, indent=2) + "\n")
    pi = result["pi_zero_2w_estimate"]["fraction_of_one_core"]
    print(f"estimation: {per_imu_us:.0f} µs per IMU sample, {period_us:.0f} µs per control period "
          f"({core_here * 100:.1f} % of a core here"
          + (f", Pi Zero 2 W ≈ {pi * 100:.0f} %" if pi else "") + "); "
          f"data-driven on the estimate {dd['mean_speed_on_estimate_m_per_s']:.3f} m/s vs "
          f"{dd['mean_speed_on_truth_m_per_s']:.3f} on truth; results in {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
