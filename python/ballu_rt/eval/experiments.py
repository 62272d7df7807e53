"""Chapter 4's experiments (§4.5–4.6): the data-driven controller under nominal and changed conditions, and
the pattern generator beside it, each run from several start states.

Metrics per run (after the settling window, ``EvalConfig.settle_s``: the 12 s transient of §4.6.1 unless
said otherwise):

* mean forward speed, and the speed tracking error |v̄ − v_cmd| plus the RMS of the 1 s moving-average speed
  minus the command;
* pelvis height band (min / mean / max) and sink-down events (``ballu_rt.analysis.metrics`` definition);
* limit-cycle spread: the pelvis height at a Poincaré section — every apex of the pelvis (v_z crossing from
  + to −) — its standard deviation and range (a perfect limit cycle has one apex height);
* in 3D: lateral drift and heading change (the pattern generator "cannot walk straight", §4.6.3);
* mean DS / SS durations (the mass changes should lengthen DS and shorten SS, §4.6.2.1).

The controllers read the simulator's truth, except in the runs "on the on-board estimate" (``state``), where
they read what the on-board estimator makes of the simulated sensors (``ballu_rt.eval.on_estimate``).
"""

from __future__ import annotations

import itertools
import math
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ballu_rt.analysis.metrics import DEFAULT_SETTLE_S, summarize
from ballu_rt.control.pattern import NOMINAL_SPEED_M_PER_S
from ballu_rt.robot import DEFAULT_ROBOT


@dataclass(frozen=True)
class Experiment:
    name: str
    title: str
    controller: str               # "data-driven", "expert" (the teacher, §4.2.1) or "pattern"
    mode: str = "2d"
    speed_m_per_s: float = NOMINAL_SPEED_M_PER_S
    overrides: dict[str, str] = field(default_factory=dict)
    dissertation: str = ""
    speed_trim: bool = False      # data-driven with the speed trim of ``control.data_driven`` (not in §4.4)
    state: str = "truth"          # what the controller reads: the simulator's "truth", or the on-board
                                  # "estimate" from the simulated sensors (``eval.on_estimate``, issue 14)


EXPERIMENTS: tuple[Experiment, ...] = (
    Experiment("nominal_2d", "nominal, 0.18 m/s, 2D", "data-driven",
               dissertation="stable periodic walking after a transient of ~12 s; pelvis 0.58–0.70 m; "
                            "the limit "
                            "cycle grows from rest and converges, with small fluctuations (Fig. 4.6, 4.7)"),
    Experiment("nominal_3d", "nominal, 0.18 m/s, 3D", "data-driven", mode="3d",
               dissertation="trained on 2D data only, it still walks straight in 3D: regulates Y and "
                            "does not "
                            "rotate about Z (§4.6.3)"),
    Experiment("pelvis_mass", "pelvis mass +6.4 %", "data-driven", overrides={"pelvis.mass_kg": "+6.4%"},
               dissertation="lower average height; shorter SS and longer DS than nominal; worse speed "
                            "tracking; "
                            "fails if increased further (Fig. 4.8 C, D)"),
    Experiment("feet_mass", "feet mass +16.5 %", "data-driven", overrides={"feet.mass_kg": "+16.5%"},
               dissertation="similar to the pelvis case although the increment is four times larger: "
                            "weight on "
                            "the feet is the better design (Fig. 4.8 E, F)"),
    Experiment("slow", "commanded 0.10 m/s", "data-driven", speed_m_per_s=0.10,
               dissertation="tiny steps, feet close together, minimal SS; average height higher than nominal "
                            "(Fig. 4.8 G, H)"),
    Experiment("fast", "commanded 0.32 m/s", "data-driven", speed_m_per_s=0.32,
               dissertation="big steps, SS as long as it can; average height lower than nominal (Fig. "
                            "4.8 I, J)"),
    Experiment("nominal_2d_trim", "nominal, 0.18 m/s, 2D, with speed trim", "data-driven", speed_trim=True,
               dissertation="(not in the dissertation: §4.4 plus an integral trim of the reference speed)"),
    Experiment("nominal_3d_trim", "nominal, 0.18 m/s, 3D, with speed trim", "data-driven", mode="3d",
               speed_trim=True, dissertation="(not in the dissertation)"),
    Experiment("slow_trim", "commanded 0.10 m/s, with speed trim", "data-driven", speed_m_per_s=0.10,
               speed_trim=True, dissertation="(not in the dissertation)"),
    Experiment("fast_trim", "commanded 0.32 m/s, with speed trim", "data-driven", speed_m_per_s=0.32,
               speed_trim=True, dissertation="(not in the dissertation)"),
    Experiment("nominal_2d_estimate", "nominal, 0.18 m/s, 2D, on the on-board estimate", "data-driven",
               state="estimate",
               dissertation="(§2.3.4's estimator in the loop: IMU, ToF and encoders with their noise "
                            "and bias)"),
    Experiment("nominal_2d_trim_estimate", "nominal, 0.18 m/s, 2D, with speed trim, on the on-board estimate",
               "data-driven", speed_trim=True, state="estimate", dissertation="(not in the dissertation)"),
    Experiment("expert_2d", "automated expert (the teacher), 0.18 m/s, 2D", "expert",
               dissertation="(no counterpart: the dissertation's teachers were human teleoperators)"),
    Experiment("pattern_2d", "pattern generator 0.94 s / 0.31 s, 2D", "pattern",
               dissertation="cyclic but irregular motion; the two legs behave differently; stabilizes "
                            "even from "
                            "a disturbed start (Fig. 4.9–4.11)"),
    Experiment("pattern_3d", "pattern generator 0.94 s / 0.31 s, 3D", "pattern", mode="3d",
               dissertation="fails to stabilize in 3D: cannot walk straight, turns (Fig. 4.12, 4.13)"),
)


@dataclass(frozen=True)
class EvalConfig:
    model: str | None = None
    """The data-driven controller's model: a path or a name (``control.policy.resolve_model``; None: the
    shipped one)."""
    duration_s: float = 40.0
    seeds: tuple[int, ...] = (0, 1, 2)
    robot: str = DEFAULT_ROBOT
    only: tuple[str, ...] = ()
    speed_trim_gain: float = 0.5
    """k of the speed trim in the ``speed_trim`` experiments (per step, m/s per m/s of error)."""
    settle_s: float = DEFAULT_SETTLE_S
    """Metrics are taken after this much of each run (``analysis.metrics.settle_window``)."""
    overrides: dict[str, str] = field(default_factory=dict)
    """Robot-file overrides of every experiment (an experiment's own overrides apply on top)."""


def apex_heights(t: np.ndarray, z: np.ndarray, vz: np.ndarray, after_s: float) -> np.ndarray:
    """Pelvis height at the Poincaré section v_z = 0 (crossing downward), after ``after_s``."""
    cross = np.flatnonzero((vz[:-1] > 0) & (vz[1:] <= 0) & (t[1:] >= after_s))
    # a crossing between samples i and i+1: interpolate z linearly at v_z = 0
    w = vz[cross] / (vz[cross] - vz[cross + 1])
    return z[cross] + w * (z[cross + 1] - z[cross])


def commanded_phase_durations(t: np.ndarray, cmd_l: np.ndarray, cmd_r: np.ndarray, after_s: float
                              ) -> dict[str, list[float]]:
    """DS (both knees relaxed) and SS (one knee bent) durations from the knee commands, complete phases."""
    ss = (np.asarray(cmd_l) > 0) | (np.asarray(cmd_r) > 0)
    edges = np.flatnonzero(ss[1:] != ss[:-1]) + 1
    out: dict[str, list[float]] = {"DS": [], "SS": []}
    for a, b in itertools.pairwise(edges):
        if t[a] >= after_s:
            out["SS" if ss[a] else "DS"].append(float(t[b] - t[a]))
    return out


def run_one(exp: Experiment, cfg: EvalConfig, seed: int) -> dict[str, Any]:
    """One run of one experiment: the sim's summary plus this chapter's metrics and the trace columns."""
    from ballu_rt.control.pattern import LEGS
    from ballu_rt.control.policy import make_controller
    from ballu_rt.sim.simulator import BalluSim
    from ballu_rt.sim.walk import simulate

    sim = BalluSim(cfg.robot, exp.mode, overrides={**cfg.overrides, **exp.overrides} or None)
    controller = make_controller(exp.controller, model=cfg.model, speed_m_per_s=exp.speed_m_per_s,
                                 first_leg=LEGS[seed % 2], seed=seed,
                                 speed_trim_gain=cfg.speed_trim_gain if exp.speed_trim else 0.0)
    ctrl = controller.impl if exp.controller == "data-driven" else None
    if exp.state == "estimate":
        from ballu_rt.eval.on_estimate import StateFromEstimator

        controller = StateFromEstimator(sim, controller, seed=seed)
    elif exp.state != "truth":
        raise ValueError(f"experiment {exp.name}: state must be 'truth' or 'estimate', got {exp.state!r}")
    trace = simulate(sim, controller, cfg.duration_s, seed=seed)
    cols = trace.as_dict()
    summary = summarize(cols, leg_length_m=sim.leg_length_m, mode=exp.mode, settle_s=cfg.settle_s)
    t, x, z, vz = cols["time_s"], cols["p_c_x"], cols["p_c_z"], cols["v_c_z"]
    settle_s = cfg.settle_s
    steady = t >= settle_s
    v_mean = summary["mean_forward_speed_after_settle_m_per_s"]
    window = max(1, round(1.0 / trace.control_period_s))
    v_avg = (x[window:] - x[:-window]) / (t[window:] - t[:-window])
    v_avg = v_avg[t[window:] >= settle_s]
    apex = apex_heights(t, z, vz, settle_s)
    if ctrl is not None:
        decisions = [d for d in ctrl.decisions if d.t_s >= settle_s]
        durations = {ph: [d.duration_s for d in decisions if d.phase == ph] for ph in ("DS", "SS")}
        fallbacks = ctrl.fallbacks
    else:
        durations = commanded_phase_durations(t, cols["cmd_L"], cols["cmd_R"], settle_s)
        fallbacks = 0
    metrics = {
        "speed_m_per_s": v_mean,
        "speed_error_m_per_s": abs(v_mean - exp.speed_m_per_s) if v_mean is not None else None,
        "speed_rms_error_m_per_s": (float(np.sqrt(np.mean((v_avg - exp.speed_m_per_s) ** 2))) if v_avg.size
                                    else None),
        "height_m": summary["pelvis_height_after_settle_m"],
        "sink_downs": summary["sink_down_events"],
        "apex_height_std_m": float(np.std(apex)) if apex.size > 1 else None,
        "apex_height_range_m": float(np.ptp(apex)) if apex.size > 1 else None,
        "apexes": int(apex.size),
        "lateral_drift_m": summary.get("lateral_drift_m"),
        "heading_change_deg": summary.get("heading_change_deg"),
        "abs_lateral_drift_m": abs(summary["lateral_drift_m"]) if "lateral_drift_m" in summary else None,
        "abs_heading_change_deg": (abs(summary["heading_change_deg"]) if "heading_change_deg" in summary
                                   else None),
        "mean_ds_s": float(np.mean(durations["DS"])) if durations["DS"] else None,
        "mean_ss_s": float(np.mean(durations["SS"])) if durations["SS"] else None,
        "fallback_decisions": fallbacks,
        "steady": bool(np.any(steady)),
    }
    keep = ("time_s", "p_c_x", "p_c_y", "p_c_z", "v_c_x", "v_c_z", "gamma_p", "cmd_L", "cmd_R")
    return {"experiment": exp.name, "seed": seed, "metrics": metrics, "summary": summary,
            "columns": {k: cols[k] for k in keep}}


def _job(args: tuple[Experiment, EvalConfig, int]) -> dict[str, Any]:
    return run_one(*args)


def run_all(cfg: EvalConfig, workers: int | None = None, progress: bool = True) -> list[dict[str, Any]]:
    """Every (experiment, seed) run, in parallel; results in experiment order, then seed order."""
    from tqdm import tqdm

    exps = [e for e in EXPERIMENTS if not cfg.only or e.name in cfg.only]
    jobs = [(e, cfg, s) for e in exps for s in cfg.seeds]
    workers = max(1, min(workers or os.cpu_count() or 1, len(jobs)))
    results: list[dict[str, Any]] = []
    with tqdm(total=len(jobs), desc="eval", unit="run", disable=not progress) as bar:
        if workers == 1:
            for job in jobs:
                results.append(_job(job))
                bar.update()
        else:
            import multiprocessing as mp

            with mp.get_context("forkserver").Pool(workers) as pool:
                for res in pool.imap_unordered(_job, jobs):
                    results.append(res)
                    bar.update()
    order = {(e.name, s): i for i, (e, _, s) in enumerate(jobs)}
    return sorted(results, key=lambda r: order[(r["experiment"], r["seed"])])


def aggregate(results: list[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Per experiment: mean and min/max over seeds of each scalar metric."""
    out: dict[str, dict[str, Any]] = {}
    for exp in EXPERIMENTS:
        runs = [r for r in results if r["experiment"] == exp.name]
        if not runs:
            continue
        agg: dict[str, Any] = {"experiment": asdict(exp), "seeds": [r["seed"] for r in runs]}
        scalars = [k for k, v in runs[0]["metrics"].items() if k != "height_m" and not isinstance(v, bool)]
        for k in scalars:
            vals = [r["metrics"][k] for r in runs
                    if isinstance(r["metrics"][k], int | float) and math.isfinite(r["metrics"][k])]
            agg[k] = ({"mean": float(np.mean(vals)), "min": float(np.min(vals)), "max": float(np.max(vals))}
                      if vals else None)
        for part in ("min", "mean", "max"):
            vals = [r["metrics"]["height_m"][part] for r in runs
                    if r["metrics"]["height_m"][part] is not None]
            agg[f"height_{part}_m"] = float(np.mean(vals)) if vals else None
        agg["sink_downs_total"] = int(sum(r["metrics"]["sink_downs"] for r in runs))
        out[exp.name] = agg
    return out


def write_results(results: list[dict[str, Any]], out: Path) -> Path:
    """Every run's columns in one npz (for replotting without re-simulating)."""
    arrays = {f"{r['experiment']}/seed{r['seed']}/{k}": np.asarray(v) for r in results
              for k, v in r["columns"].items()}
    path = out / "runs.npz"
    np.savez_compressed(path, **arrays)
    return path
