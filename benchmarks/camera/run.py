"""The camera tracker (§4.5.2) on this machine, written as JSON.

    .venv/bin/python benchmarks/camera/run.py --out benchmarks/results/camera.json [--quick] [-q]
    ballu-rt bench camera --out benchmarks/results/camera.json [--quick]

- pipeline: BALLU2 walks with the pattern generator (2D, in this process); every frame of the rig's camera
  (60 Hz) is rendered by MuJoCo (EGL, software) and goes through the tracker: time per frame of rendering,
  detection (HSV, morphology, contours, moments, median depth), deprojection (3D + covariance) and filtering
  (the update and the 100 Hz predictions between frames); and the tracked state against the simulator's truth
  (RMS of pelvis x/z and their velocities, front-foot x), with two figures next to the JSON: a frame with
  the LEDs found circled (camera_frame.png) and the tracked state against the truth (camera_tracking.png);
- walking (30 s: as long as the camera sees the robot): `ballu-rt up` of config/sim-data-driven.yaml (the
  data-driven controller on the simulator's truth) and config/sim-camera.yaml (on the camera tracker's
  state), the same seeds (the bridge's start state and sensor noise; the camera's depth noise), logs read
  back: speed after the settling window, pelvis height band, sink-downs (ballu_rt.analysis.metrics on
  sim_truth), the phase durations the controller chose, and the state's error against the truth along the
  run. Goal (issue 14): ≥ 90 % of the speed on truth, no sink-down.

The machine is shared (2 cores): read the times as this machine's.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np

REPO = Path(__file__).resolve().parents[2]
QUIET = False
#: The walks' length: the rig's camera sees x = −0.5 … 4.5 m, where a walk from x = 0 is for about 30 s.
WALK_S = 30.0


def stats_ms(samples_ns: list[int]) -> dict[str, float]:
    a = np.asarray(samples_ns, float) * 1e-6
    return {"mean": float(a.mean()), "p50": float(np.percentile(a, 50)), "p95": float(np.percentile(a, 95)),
            "max": float(a.max()), "n": int(a.size)}


def rms(x: np.ndarray) -> float:
    x = x[np.isfinite(x)]
    return float(np.sqrt(np.mean(x ** 2))) if x.size else float("nan")


def annotated(frame: Any, blobs: dict[str, Any], rig: Any) -> np.ndarray:
    """The frame with each detected LED circled in white and named."""
    import cv2

    img = frame.rgb.copy()
    for name, b in blobs.items():
        radius = max(6, round(2 * (b.area_px / np.pi) ** 0.5))
        cv2.circle(img, (round(b.u_px), round(b.v_px)), radius, (255, 255, 255), 1, cv2.LINE_AA)
        cv2.putText(img, name, (round(b.u_px) + radius + 2, round(b.v_px) + 4), cv2.FONT_HERSHEY_SIMPLEX, 0.4,
                    (255, 255, 255), 1, cv2.LINE_AA)
    return img


def figures(trace: dict[str, list], frame_png: np.ndarray, stem: Path) -> list[str]:
    """``<stem>_frame.png`` (a rendered frame, LEDs circled) and ``<stem>_tracking.png`` (tracked vs true)."""
    import matplotlib

    matplotlib.use("Agg")
    import imageio.v3 as iio
    import matplotlib.pyplot as plt

    frame_file, plot_file = Path(f"{stem}_frame.png"), Path(f"{stem}_tracking.png")
    iio.imwrite(frame_file, frame_png)
    t = np.array(trace["t"])
    fig, axes = plt.subplots(4, 1, figsize=(9, 9), sharex=True)
    for ax, key, label in zip(axes, ("p_c_z", "v_c_x", "v_c_z", "p_FF_x"),
                              ("pelvis z (m)", "pelvis vx (m/s)", "pelvis vz (m/s)", "front foot x (m)"),
                              strict=True):
        ax.plot(t, np.array(trace[f"true_{key}"]), "k-", lw=1.2, label="simulator truth")
        ax.plot(t, np.array(trace[f"est_{key}"]), "C1-", lw=0.9, label="camera tracker")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper right")
    axes[-1].set_xlabel("time (s)")
    fig.suptitle("camera tracker (D435i-like RGB-D, 60 Hz frames, 100 Hz CA Kalman filter) vs truth")
    fig.tight_layout()
    fig.savefig(plot_file, dpi=110)
    plt.close(fig)
    return [str(frame_file), str(plot_file)]


def pipeline(duration_s: float, stem: Path | None = None) -> dict[str, Any]:
    from ballu_rt.bus.table import ChannelTable
    from ballu_rt.config.paths import channels_file
    from ballu_rt.control.pattern import PatternGenerator
    from ballu_rt.estimation.camera.rig import load_rig
    from ballu_rt.estimation.camera.tracker import CameraTracker
    from ballu_rt.robot import load_robot
    from ballu_rt.sim.camera import MujocoCamera, camera_model
    from ballu_rt.sim.simulator import BalluSim
    from ballu_rt.state.observation import FIELD_INDEX as I
    from ballu_rt.state.record import observation_from_record

    robot, rig = load_robot("ballu2"), load_rig()
    dtype = ChannelTable.load(channels_file()).record_dtype("robot_state")
    sim = BalluSim(robot, "2d")
    sim.reset()
    truth_rec, est_rec = np.zeros((), dtype), np.zeros((), dtype)
    pattern = PatternGenerator()
    times = {k: [] for k in ("render", "detect", "deproject", "filter", "predict_tick")}
    errors = {k: [] for k in ("p_c_x", "p_c_z", "v_c_x", "v_c_z", "p_FF_x")}
    trace: dict[str, list] = {"t": [], **{f"{w}_{k}": [] for k in errors for w in ("true", "est")}}
    picture = None
    period_ns = round(1e9 / rig.camera.frame_rate_hz)
    next_frame = 0
    with MujocoCamera(camera_model(robot, "2d", rig), rig, seed=0) as cam:
        tracker = CameraTracker(rig)
        cam.render(sim.data.qpos, 0)  # warm-up: the first frame compiles shaders
        filter_ns = 0
        while sim.time_s < duration_s:
            t = round(sim.time_s * 1e9)
            if t >= next_frame:
                next_frame += period_ns
                t0 = time.perf_counter_ns()
                frame = cam.render(sim.data.qpos, t)
                t1 = time.perf_counter_ns()
                blobs = tracker.detector.detect(frame)
                t2 = time.perf_counter_ns()
                if picture is None and sim.time_s >= 3.0 and len(blobs) == len(rig.leds):
                    picture = annotated(frame, blobs, rig)
                measured = tracker.measure(blobs)
                t3 = time.perf_counter_ns()
                tracker.update(measured, t)
                t4 = time.perf_counter_ns()
                times["render"].append(t1 - t0)
                times["detect"].append(t2 - t1)
                times["deproject"].append(t3 - t2)
                filter_ns = t4 - t3  # the predictions until the next frame are added below
            t5 = time.perf_counter_ns()
            tracker.fill_record(est_rec, t)
            dt = time.perf_counter_ns() - t5
            times["predict_tick"].append(dt)
            filter_ns += dt
            if t + 10_000_000 >= next_frame:
                times["filter"].append(filter_ns)
                filter_ns = 0
            if sim.time_s >= 2.0:  # after the start transient
                sim.write_state(truth_rec, sim.observation_vector(), t_ns=t)
                est, tru = observation_from_record(est_rec), observation_from_record(truth_rec)
                trace["t"].append(sim.time_s)
                for key in errors:
                    errors[key].append(est[I[key]] - tru[I[key]])
                    trace[f"true_{key}"].append(tru[I[key]])
                    trace[f"est_{key}"].append(est[I[key]])
            sim.step(pattern(sim.time_s))
    files = figures(trace, picture, stem) if stem is not None and picture is not None else []
    return {
        "figures": files,
        "duration_s": duration_s,
        "resolution_px": [rig.camera.intrinsics.width_px, rig.camera.intrinsics.height_px],
        "frame_rate_hz": rig.camera.frame_rate_hz, "filter_rate_hz": rig.filter.rate_hz,
        "per_frame_ms": {k: stats_ms(v) for k, v in times.items() if k != "predict_tick"},
        "per_filter_tick_ms": stats_ms(times["predict_tick"]),
        "rms_error_vs_truth_after_2_s": {f"{k}_{'m' if k.startswith('p') else 'm_per_s'}": rms(np.array(v))
                                         for k, v in errors.items()},
    }


def launch_text(name: str, seed: int) -> str:
    """A shipped launch file with the bridge's seed (and the tracker's) set, loadable from anywhere."""
    text = (REPO / "config" / name).read_text()
    text = text.replace('"{config_dir}/controllers/', f'"{REPO}/config/controllers/')
    text = text.replace("channels: channels.yaml", f"channels: {REPO}/config/channels.yaml")
    for old in ('--seed, "0"]',):
        assert old in text, (name, old)
        text = text.replace(old, f'--seed, "{seed}"]')
    return text


def phase_durations(knee_cmd: np.ndarray, settle_s: float) -> dict[str, float]:
    """Mean DS and SS durations the controller commanded (from knee_cmd), after the settling window."""
    t = knee_cmd["t_ns"] * 1e-9
    targets = knee_cmd["knee_target_rad"]
    bent = (targets > targets.min() + 1e-9).any(axis=1)
    edges = np.flatnonzero(np.diff(bent.astype(int))) + 1
    spans = [(bool(bent[a]), t[b] - t[a]) for a, b in itertools.pairwise(edges) if t[a] >= settle_s]
    ds = [d for b, d in spans if not b]
    ss = [d for b, d in spans if b]
    return {"mean_ds_s": float(np.mean(ds)) if ds else float("nan"),
            "mean_ss_s": float(np.mean(ss)) if ss else float("nan"), "phases": len(spans)}


def walk(name: str, seed: int, duration_s: float, tmp: Path) -> dict[str, Any]:
    from ballu_rt.analysis.metrics import settle_window, summarize
    from ballu_rt.log import read_log
    from ballu_rt.robot import load_robot
    from ballu_rt.state.record import columns_from_records

    launch = tmp / f"{Path(name).stem}-{seed}.yaml"
    launch.write_text(launch_text(name, seed))
    out = tmp / f"{Path(name).stem}-{seed}"
    cmd = [sys.executable, "-m", "ballu_rt.cli", "up", str(launch), "-n", f"benchcam{os.getpid()}",
           "--duration", str(duration_s), "-o", str(out), "--no-after-stop", "-q"]
    t0 = time.monotonic()
    res = subprocess.run(cmd, capture_output=True, text=True, env={**os.environ, "MUJOCO_GL": "egl"})
    wall = time.monotonic() - t0
    if res.returncode != 0:
        raise RuntimeError(f"{name} seed {seed}: exit {res.returncode}\n{res.stdout[-2000:]}\n"
                           f"{res.stderr[-2000:]}")
    log = read_log(out / "log")
    truth = columns_from_records(log["sim_truth"].records)
    settle, _ = settle_window(duration_s)
    summary = summarize(truth, leg_length_m=load_robot("ballu2").leg_length_m, mode="2d", settle_s=settle)
    result: dict[str, Any] = {
        "seed": seed, "wall_s": wall,
        "speed_after_settle_m_per_s": summary["mean_forward_speed_after_settle_m_per_s"],
        "pelvis_height_after_settle_m": summary["pelvis_height_after_settle_m"],
        "sink_down_events": summary["sink_down_events"],
        **phase_durations(log["knee_cmd"].records, settle),
    }
    if "state" in log.channels:
        state = log["state"].records
        result["state_source"] = sorted({int(s) for s in state["source"]})
        est = columns_from_records(state)
        by_t = {round(tt * 1e9): i for i, tt in enumerate(truth["time_s"])}
        idx = np.array([by_t.get(round(tt * 1e9), -1) for tt in est["time_s"]])
        ok = (idx >= 0) & (est["time_s"] >= 2.0)
        result["state_rms_error_after_2_s"] = {
            k: rms(est[k][ok] - truth[k][idx[ok]]) for k in ("p_c_x", "p_c_z", "v_c_x", "v_c_z", "p_FF_x")}
        result["pelvis_valid_fraction"] = float(state["pelvis_valid"].mean())
        result["feet_valid_fraction"] = float(state["feet_valid"].mean())
        lost = np.flatnonzero(~state["pelvis_valid"] & (est["time_s"] >= 2.0))
        # where the pelvis LED was first lost (the edge of the camera's view, or a leg in front of it)
        result["pelvis_first_lost"] = None if not lost.size else {
            "t_s": float(est["time_s"][lost[0]]), "pelvis_x_m": float(truth["p_c_x"][idx[lost[0]]])}
    return result


def main() -> int:
    global QUIET
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", required=True, help="the results file (JSON)")
    p.add_argument("--quick", action="store_true", help="one seed, 20 s walks, 5 s of frames (about 3 min)")
    p.add_argument("--quiet", "-q", action="store_true")
    a = p.parse_args()
    QUIET = a.quiet
    seeds, duration = ([0], 20.0) if a.quick else ([0, 1, 2], WALK_S)
    results: dict[str, Any] = {
        "machine": {"cpu": platform.processor() or platform.machine(), "cores": os.cpu_count(),
                    "python": platform.python_version()},
        "command": " ".join([Path(sys.argv[0]).name, *sys.argv[1:]]),
    }
    if not QUIET:
        print("camera pipeline on a pattern-generator walk ...", file=sys.stderr)
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    results["pipeline"] = pipeline(5.0 if a.quick else 20.0, out.parent / out.stem)
    walks: dict[str, list] = {"truth": [], "camera": []}
    with tempfile.TemporaryDirectory(prefix="bench-camera-") as tmp:
        for seed in seeds:
            for key, name in (("truth", "sim-data-driven.yaml"), ("camera", "sim-camera.yaml")):
                if not QUIET:
                    print(f"walking: {name} seed {seed}, {duration:g} s ...", file=sys.stderr)
                walks[key].append(walk(name, seed, duration, Path(tmp)))
    results["walks"] = {"duration_s": duration, "seeds": seeds, **walks}
    speeds = {k: [w["speed_after_settle_m_per_s"] for w in v] for k, v in walks.items()}
    results["walks"]["speed_ratio_camera_over_truth"] = [
        c / t for c, t in zip(speeds["camera"], speeds["truth"], strict=True)]
    results["walks"]["goal_met"] = bool(
        np.mean(speeds["camera"]) >= 0.9 * np.mean(speeds["truth"])
        and all(w["sink_down_events"] == 0 for w in walks["camera"]))
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(json.dumps(results, indent=2) + "\n")
    if not QUIET:
        per_frame = {k: round(v["mean"], 3) for k, v in results["pipeline"]["per_frame_ms"].items()}
        brief = {"per_frame_ms": per_frame, "speeds": speeds, "goal_met": results["walks"]["goal_met"]}
        print(json.dumps(brief, indent=1), file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
