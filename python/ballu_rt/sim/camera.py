"""The simulated RGB-D camera of the camera tracker: the rig's LEDs and camera added to BALLU's MuJoCo model
(``MjSpec``), and frames rendered offscreen (``MUJOCO_GL=egl``) with a D435i-like depth error.

    rig = load_rig("ballu2-d435i")
    model = camera_model(robot, "2d", rig)          # build_spec + add_camera_rig, compiled
    cam = MujocoCamera(model, rig, seed=0)
    frame = cam.render(qpos, t_ns)                  # ballu_rt.estimation.camera.frames.Frame

The LEDs are emissive spheres (sites: drawn, no mass, no contact, so the physics is that of the bridge's
model and the qpos of ``sim_qpos`` fits). The camera is a MuJoCo camera with the rig's pinhole intrinsics
(``focal_pixel``/``principal_pixel`` on a sensor of the image's size) at the rig's pose. One ``mjr_render``
per frame fills the colour and the depth buffer; the depth buffer (OpenGL's non-linear [0, 1]) is converted
to metres along the optical axis with the near and far planes; then the stereo error σ_z = z²·s/(f·b) of the
rig's ``depth_noise``, holes (``invalid_fraction``), the depth range and the Z16 depth unit are applied.
"""

from __future__ import annotations

import os
from typing import TYPE_CHECKING

import numpy as np

from ballu_rt.errors import BalluError
from ballu_rt.estimation.camera.frames import Frame
from ballu_rt.estimation.camera.rig import Intrinsics, Rig

if TYPE_CHECKING:
    import mujoco

    from ballu_rt.robot import Robot

CAMERA_NAME = "tracker_camera"
LED_SITE_PREFIX = "led_"
LED_GROUP = 0    # a site group drawn by default
HIDDEN_GROUP = 5  # a site group MuJoCo does not draw by default (mjvOption.sitegroup)


def led_site(led: str) -> str:
    return LED_SITE_PREFIX + led


def camera_quat_wxyz(world_from_cv: np.ndarray) -> list[float]:
    """The MuJoCo camera orientation (it looks along its −z, image up = its +y) of an OpenCV camera frame."""
    import mujoco

    rot = world_from_cv @ np.diag([1.0, -1.0, -1.0])
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, rot.flatten())
    return quat.tolist()


def add_camera_rig(spec: mujoco.MjSpec, rig: Rig) -> mujoco.MjSpec:
    """Add the rig's LEDs (emissive sphere sites, on the sites the rig names, at their offsets) and its camera
    to ``spec`` (in place, returned); the offscreen buffer is enlarged to the camera's image if needed."""
    import mujoco

    for led in rig.leds:
        anchor = spec.site(led.site)
        if anchor is None:
            raise BalluError(f"camera rig {rig.name}: LED {led.name} is on site {led.site!r}, which the "
                             "model does not have")
        body = anchor.parent
        spec.add_material(name=led_site(led.name), emission=1.0, specular=0.0, shininess=0.0,
                          rgba=[*led.rgb, 1.0])
        body.add_site(name=led_site(led.name), type=mujoco.mjtGeom.mjGEOM_SPHERE, group=LED_GROUP,
                      size=[led.radius_m, 0.0, 0.0], pos=(np.asarray(anchor.pos) + led.offset_m).tolist(),
                      quat=[1.0, 0.0, 0.0, 0.0], material=led_site(led.name), rgba=[*led.rgb, 1.0])
    k = rig.camera.intrinsics
    spec.worldbody.add_camera(
        name=CAMERA_NAME, pos=rig.camera.position_m.tolist(),
        quat=camera_quat_wxyz(rig.camera.world_from_camera),
        resolution=[k.width_px, k.height_px], sensor_size=[float(k.width_px), float(k.height_px)],
        focal_pixel=[k.fx_px, k.fy_px], principal_pixel=principal_offset_px(k))
    g = spec.visual.global_
    g.offwidth, g.offheight = max(g.offwidth, k.width_px), max(g.offheight, k.height_px)
    return spec


def principal_offset_px(k: Intrinsics) -> list[float]:
    """MuJoCo's principal point (``principal_pixel``) of OpenCV's (cx, cy): MuJoCo takes an offset of the
    image centre from the principal point, (centre − c) on both axes, where OpenCV's pixel centres are whole
    numbers (the image centre is ((W − 1)/2, (H − 1)/2)). Checked by rendering with the principal point off
    the centre (tests/estimation/camera)."""
    return [(k.width_px - 1) / 2.0 - k.cx_px, (k.height_px - 1) / 2.0 - k.cy_px]


def with_depth_error(depth_m: np.ndarray, rig: Rig, rng: np.random.Generator) -> np.ndarray:
    """The rig's depth error applied to an exact depth image (metres, 0 = none): the stereo error
    σ_z = z²·s/(f·b) per pixel, the depth unit, the depth range, holes."""
    dn, cam = rig.depth_noise, rig.camera
    z = depth_m.astype(np.float64)
    valid = z > 0
    z = np.where(valid, z + rng.standard_normal(z.shape) * dn.std_m(z), 0.0)
    if dn.depth_unit_m > 0:
        z = np.round(z / dn.depth_unit_m) * dn.depth_unit_m
    valid &= (z >= cam.depth_min_m) & (z <= cam.depth_max_m)
    if dn.invalid_fraction > 0:
        valid &= rng.random(z.shape) >= dn.invalid_fraction
    return np.where(valid, z, 0.0).astype(np.float32)


def camera_model(robot: Robot, mode: str, rig: Rig) -> mujoco.MjModel:
    """BALLU's model (``build_spec``) with the rig added, compiled."""
    from ballu_rt.sim.model import build_spec

    return add_camera_rig(build_spec(robot, mode), rig).compile()


class MujocoCamera:
    """Renders the rig's camera for a qpos (``render(qpos, t_ns)``); ``ballu_rt.nodes.camera_tracker`` makes
    it a ``FrameSource`` of the bridge's joint positions.

    Not thread-safe (one GL context). ``hide`` leaves LEDs out of the frames (a test's occlusion).
    """

    def __init__(self, model: mujoco.MjModel, rig: Rig, *, seed: int = 0, noise: bool = True) -> None:
        os.environ.setdefault("MUJOCO_GL", "egl")
        import mujoco

        self.mujoco = mujoco
        self.model, self.rig = model, rig
        self.intrinsics = rig.camera.intrinsics
        self.noise = noise
        self.rng = np.random.default_rng(seed)
        self.data = mujoco.MjData(model)
        k = self.intrinsics
        self.width, self.height = k.width_px, k.height_px
        self.cam_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, CAMERA_NAME)
        if self.cam_id < 0:
            raise BalluError(f"the model has no camera {CAMERA_NAME!r} (add_camera_rig)")
        self.gl = mujoco.GLContext(self.width, self.height)
        self.gl.make_current()
        self.scene = mujoco.MjvScene(model, maxgeom=1000)
        self.option = mujoco.MjvOption()
        self.camera = mujoco.MjvCamera()
        self.camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self.camera.fixedcamid = self.cam_id
        self.context = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self.context)
        self.rect = mujoco.MjrRect(0, 0, self.width, self.height)
        self._rgb = np.empty((self.height, self.width, 3), np.uint8)
        self._depth = np.empty((self.height, self.width), np.float32)
        extent = model.stat.extent
        self.near_m, self.far_m = model.vis.map.znear * extent, model.vis.map.zfar * extent
        self._led_sites = {led.name: model.site(led_site(led.name)).id for led in rig.leds}

    def hide(self, *leds: str) -> None:
        """Leave these LEDs out of the frames (an occlusion) and draw every other one."""
        unknown = set(leds) - set(self._led_sites)
        if unknown:
            raise ValueError(f"no LED {sorted(unknown)}; the rig has {sorted(self._led_sites)}")
        for name, i in self._led_sites.items():
            self.model.site_group[i] = HIDDEN_GROUP if name in leds else LED_GROUP

    def led_positions_m(self) -> dict[str, np.ndarray]:
        """The LED centres of the last rendered qpos (world frame)."""
        return {name: self.data.site_xpos[i].copy() for name, i in self._led_sites.items()}

    def depth_to_metres(self, depth_buffer: np.ndarray) -> np.ndarray:
        """OpenGL's depth buffer (0 at the near plane, 1 at the far plane, hyperbolic in z) to z in metres."""
        n, f = self.near_m, self.far_m
        return (n / (1.0 - depth_buffer * (1.0 - n / f))).astype(np.float32)

    def render_exact(self, qpos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(rgb, depth in metres, 0 where nothing is within the far plane), without the depth error."""
        mj = self.mujoco
        self.data.qpos[:] = qpos
        mj.mj_kinematics(self.model, self.data)
        mj.mj_camlight(self.model, self.data)
        self.gl.make_current()
        mj.mjv_updateScene(self.model, self.data, self.option, None, self.camera, mj.mjtCatBit.mjCAT_ALL,
                           self.scene)
        mj.mjr_render(self.rect, self.scene, self.context)
        mj.mjr_readPixels(self._rgb, self._depth, self.rect, self.context)
        rgb = np.flipud(self._rgb).copy()  # OpenGL's rows run bottom-up
        raw = np.flipud(self._depth)
        depth = self.depth_to_metres(raw)
        depth[raw >= 1.0] = 0.0  # the background: nothing to measure
        return rgb, depth

    def render(self, qpos: np.ndarray, t_ns: int) -> Frame:
        rgb, depth = self.render_exact(qpos)
        if self.noise:
            depth = self.add_depth_error(depth)
        return Frame(t_ns, rgb, depth)

    def add_depth_error(self, depth_m: np.ndarray) -> np.ndarray:
        return with_depth_error(depth_m, self.rig, self.rng)

    def close(self) -> None:
        if self.gl is not None:
            self.context.free()
            self.gl.free()
            self.gl = None

    def __enter__(self) -> MujocoCamera:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
