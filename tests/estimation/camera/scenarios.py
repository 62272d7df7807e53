"""Rendered-frame scenarios of the camera tracker, run in a child process of the tests (``python
scenarios.py OUT.npz``): MuJoCo's EGL context must not share a process with torch, and the GL backend is
chosen when mujoco is first imported (``MUJOCO_GL``), which a test process may have done long before.

BALLU2 walks 3 s with the pattern generator (2D). Every frame (60 Hz) is rendered once; its exact depth
measures the detection and deprojection against the model's LED sites, its noisy depth feeds the tracker
(100 Hz), with the right foot's LED hidden for 8 frames (less than ``max_coast_s``) and the left foot's for
0.4 s (more). A fresh tracker also gets one frame with every LED hidden, and a camera with its principal
point off the image centre is checked like the first.
"""

from __future__ import annotations

import dataclasses
import os
import sys

os.environ["MUJOCO_GL"] = "egl"

import mujoco
import numpy as np

from ballu_rt.control.pattern import PatternGenerator
from ballu_rt.estimation.camera.deproject import visible_fraction
from ballu_rt.estimation.camera.frames import Frame
from ballu_rt.estimation.camera.rig import LED_NAMES, load_rig
from ballu_rt.estimation.camera.tracker import CameraTracker
from ballu_rt.robot import load_robot
from ballu_rt.sim.camera import MujocoCamera, camera_model
from ballu_rt.sim.simulator import BalluSim
from ballu_rt.state.observation import FIELD_INDEX
from ballu_rt.state.record import observation_from_record

DURATION_S = 3.0
HIDE = {"right_foot": (1.5, 1.5 + 8 / 60 - 1e-9), "left_foot": (2.2, 2.6)}


def visible(blob: object, led: str, p_world: np.ndarray, rig: object) -> float:
    """The visible fraction of an LED's disc in a frame (``deproject.visible_fraction``)."""
    p_cam = rig.calibration.rotation.T @ (p_world - rig.calibration.position_m)
    return visible_fraction(blob, rig.led(led).radius_m, p_cam, rig.camera.intrinsics)


def walk(sim: BalluSim) -> tuple[np.ndarray, np.ndarray]:
    """(times ns, qpos) of a pattern-generator walk, one row per control period."""
    pattern = PatternGenerator()
    sim.reset()
    times, qpos = [], []
    while sim.time_s < DURATION_S - 1e-9:
        times.append(round(sim.time_s * 1e9))
        qpos.append(sim.data.qpos.copy())
        sim.step(pattern(sim.time_s))
    return np.array(times), np.array(qpos)


def main(out: str) -> None:
    from ballu_rt.bus.table import ChannelTable
    from ballu_rt.config.paths import channels_file

    dtype = ChannelTable.load(channels_file()).record_dtype("robot_state")
    robot = load_robot("ballu2")
    rig = load_rig()
    sim = BalluSim(robot, "2d")
    times, qpos = walk(sim)
    period_ns = round(1e9 / rig.camera.frame_rate_hz)
    keys = ("frame_t", "exact_err", "exact_found", "exact_visible", "noisy_err", "noisy_cov", "tick_t",
            "valid", "track_err", "track_pos_var", "pelvis_rec_err", "hidden")
    res: dict[str, list] = {k: [] for k in keys}
    with MujocoCamera(camera_model(robot, "2d", rig), rig, seed=1) as cam:
        tracker = CameraTracker(rig)
        next_frame = 0
        rec = np.zeros((), dtype)
        for t, q in zip(times, qpos, strict=True):
            if t >= next_frame:
                next_frame += period_ns
                hidden = [n for n, (a, b) in HIDE.items() if a <= t * 1e-9 <= b]
                cam.hide(*hidden)
                rgb, depth = cam.render_exact(q)
                truth = cam.led_positions_m()
                detect = tracker.detector.detect
                exact = tracker.measure(detect(Frame(int(t), rgb, depth)))
                noisy = tracker.measure(detect(Frame(int(t), rgb, cam.add_depth_error(depth))))
                res["frame_t"].append(t)
                res["hidden"].append([n in hidden for n in LED_NAMES])
                res["exact_found"].append([n in exact for n in LED_NAMES])
                res["exact_visible"].append([visible(exact[n][0], n, exact[n][1], rig) if n in exact else 0.0
                                             for n in LED_NAMES])
                res["exact_err"].append([exact[n][1] - truth[n] if n in exact else np.full(3, np.nan)
                                         for n in LED_NAMES])
                res["noisy_err"].append([noisy[n][1] - truth[n] if n in noisy else np.full(3, np.nan)
                                         for n in LED_NAMES])
                res["noisy_cov"].append([noisy[n][2] if n in noisy else np.full((3, 3), np.nan)
                                         for n in LED_NAMES])
                tracker.update(noisy, int(t))
            tracker.fill_record(rec, int(t))
            cam.data.qpos[:] = q
            mujoco.mj_kinematics(cam.model, cam.data)
            truth = cam.led_positions_m()
            res["tick_t"].append(t)
            res["valid"].append([tracker.tracks[n].valid(int(t)) for n in LED_NAMES])
            res["track_err"].append([tracker.tracks[n].position - truth[n] if tracker.tracks[n].started
                                     else np.full(3, np.nan) for n in LED_NAMES])
            res["track_pos_var"].append([np.trace(tracker.tracks[n].cov([0, 3, 6])) for n in LED_NAMES])
            pelvis_true = cam.data.site_xpos[cam.model.site("pelvis_center").id]
            o = observation_from_record(rec)
            xz = [FIELD_INDEX["p_c_x"], FIELD_INDEX["p_c_z"]]
            res["pelvis_rec_err"].append(o[xz] - pelvis_true[[0, 2]])
        # A frame without any LED, to a fresh tracker.
        cam.hide(*LED_NAMES)
        blank = cam.render(qpos[-1], int(times[-1]))
        fresh = CameraTracker(rig)
        found = fresh.add_frame(blank)
        blank_rec = fresh.fill_record(np.zeros((), dtype), int(times[-1]))
        # ... and to the tracker that has been following: it coasts, then gives up.
        tracker.add_frame(blank)
        late = int(times[-1]) + round(rig.filter.max_coast_s * 1e9) + 10_000_000
        coasted = tracker.fill_record(np.zeros((), dtype), late)
    k = rig.camera.intrinsics
    shifted_k = dataclasses.replace(k, cx_px=k.cx_px + 40, cy_px=k.cy_px - 25)
    shifted = dataclasses.replace(rig, camera=dataclasses.replace(rig.camera, intrinsics=shifted_k))
    shifted_err = []
    with MujocoCamera(camera_model(robot, "2d", shifted), shifted, noise=False) as cam:
        tracker = CameraTracker(shifted)
        for q in qpos[100::40]:
            f = cam.render(q, 0)
            m = tracker.measure(tracker.detector.detect(f))
            truth = cam.led_positions_m()
            shifted_err.append([m[n][1] - truth[n] if n in m else np.full(3, np.nan) for n in LED_NAMES])
    np.savez(out, **{key: np.array(v) for key, v in res.items()}, blank_found=len(found),
             blank_pelvis_valid=bool(blank_rec["pelvis_valid"]),
             blank_feet_valid=bool(blank_rec["feet_valid"]),
             coasted_pelvis_valid=bool(coasted["pelvis_valid"]),
             coasted_feet_valid=bool(coasted["feet_valid"]),
             shifted_err=np.array(shifted_err), hide=np.array([HIDE[n] for n in ("right_foot", "left_foot")]))


if __name__ == "__main__":
    main(sys.argv[1])
