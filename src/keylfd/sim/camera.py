"""Overhead RGB-D camera of the World: rendering plus a structured-light depth noise model.

The camera imitates an ASUS Xtion Pro Live: 640 x 480, vertical field of view
45 deg (horizontal ~58 deg), square pixels.  MuJoCo renders colour and metric
depth (distance along the optical axis); :class:`DepthNoise` then degrades the
depth the way structured-light sensors do:

* Gaussian noise with a standard deviation growing with the square of the
  distance, ``sigma = k z^2`` (k = 1.5e-3 / m, about 2 mm at 1.2 m; Khoshelham &
  Elberink, Sensors 2012, report this quadratic law for the Kinect's disparity
  sensor, which the Xtion shares);
* optional quantisation of the disparity (depth steps growing as z^2);
* missing depth at depth discontinuities (the projector's pattern is occluded or
  smeared there): pixels whose 3 x 3 neighbourhood spans more than
  ``edge_jump`` relative depth;
* a small fraction of random dropouts, and nothing beyond ``max_range``.

The noise generator is seeded from the World's seed and re-seeded on reset, so
the same seed gives the same noisy frames.

Colour goes through an auto-exposure and a tone curve (:class:`Exposure`), as
the Xtion's own does: the rendered image is scaled so that its median luminance
sits at a target, and highlights roll off below white instead of clipping.  The
scene's lights (:mod:`keylfd.sim.workplace`) leave headroom in the render, so
that nothing clips there even with 30 % more light, and the exposure brings the
image back: colours depend on the objects, not on how bright the room is, and
the white bowl (albedo 0.92) is no flat white square.

The exposure is metered once per scene and then held (``Exposure.lock``), as a
set-up for colour measurement locks a camera's auto-exposure after its warm-up
(OpenNI's ``setAutoExposureEnabled(false)``, librealsense's
``RS2_OPTION_ENABLE_AUTO_EXPOSURE = 0``): the gain is computed at the first
frame rendered after the World is built or reset and kept until the next
reset.  Metered anew in every frame, the gain followed whatever entered the
view -- the arm over the bowl lowered the metered median and brightened every
unchanged object with it -- so an object's colour carried the arm's position.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
from scipy.ndimage import maximum_filter, minimum_filter

from keylfd.errors import SimulationError
from keylfd.perception.cloud import PointCloud
from keylfd.robot import Capture
from keylfd.sim import layout
from keylfd.sim.handle import WorldHandle

#: MuJoCo camera axes (x right, y up, looking along -z) to OpenCV axes (x right, y down, z forward).
MJ_TO_CV = np.diag([1.0, -1.0, -1.0])


@dataclass(frozen=True)
class DepthNoise:
    """Parameters of the structured-light depth degradation (see module docstring).

    Parameters
    ----------
    sigma_per_m2 : float
        k in ``sigma = k z^2`` (metres of noise per squared metre of depth).
    edge_jump : float
        Relative depth span in a 3 x 3 window above which a pixel is dropped.
    dropout : float
        Fraction of pixels dropped at random.
    quantize : bool
        Quantise disparity with ``disparity_step`` pixels (baseline ``baseline`` m).
    max_range : float
        Depths beyond this (m) are missing.
    """

    sigma_per_m2: float = 1.5e-3
    edge_jump: float = 0.04
    dropout: float = 0.003
    quantize: bool = False
    disparity_step: float = 0.125
    baseline: float = 0.075
    max_range: float = 3.5

    def apply(self, depth: np.ndarray, fx: float, rng: np.random.Generator) -> np.ndarray:
        """Noisy copy of ``depth`` (H, W) metres; missing pixels are NaN."""
        # float32 throughout: the sensor's millimetre noise does not need more, and it halves the cost.
        z = np.asarray(depth, dtype=np.float32)
        valid = np.isfinite(z) & (z > 0) & (z <= self.max_range)
        filled = np.where(valid, z, np.float32(self.max_range))
        span = maximum_filter(filled, size=3) - minimum_filter(filled, size=3)
        edge = span > np.float32(self.edge_jump) * filled
        noise = rng.standard_normal(z.shape, dtype=np.float32)
        noisy = filled + noise * np.float32(self.sigma_per_m2) * filled * filled
        if self.quantize:
            disparity = fx * self.baseline / noisy
            noisy = fx * self.baseline / (np.round(disparity / self.disparity_step) * self.disparity_step)
        drop = rng.random(z.shape, dtype=np.float32) < self.dropout
        keep = valid & ~edge & ~drop
        return np.where(keep, noisy.astype(np.float64), np.nan)


@dataclass(frozen=True)
class Exposure:
    """Auto-exposure and tone curve: one gain for the whole image, so that its median luminance is ``target``,
    then a highlight knee instead of a hard clip.

    The median (not the mean) meters the scene the way a camera's matrix metering
    does for a table top: the table and floor fill most of the view.  Still, an arm
    over the object changes the median by some per cent, so by default the camera
    meters once per scene and holds that gain (``lock``).  Values up to ``knee`` stay linear;
    above it they are compressed smoothly towards 255 (``knee + (255 - knee)(1 -
    exp(-(x - knee) / (255 - knee)))``, rounding to 255 only for x above ~1.9 x 255), as a
    camera's tone curve rolls highlights off: a white bowl keeps its shading and
    the beans on it their contrast.  MuJoCo renders linearly (no gamma), so the gain
    undoes a change of the light's intensity exactly, up to the 8-bit rounding of
    the rendered image (at most ``0.5 * gain + 0.5`` per channel).

    Parameters
    ----------
    target : float
        Median luminance (Rec. 601 weights, 0..255) of the exposed image.
    knee : float
        Start of the highlight roll-off (0..255).
    min_gain, max_gain : float
        Range of the gain (a real sensor's exposure time and analogue gain are bounded).
    lock : bool
        Meter at the first frame of a scene and hold the gain until the camera is
        unlocked (:meth:`OverheadCamera.unlock_exposure`, called by ``World.reset``);
        False meters every frame.
    """

    target: float = 166.0
    knee: float = 192.0
    min_gain: float = 0.25
    max_gain: float = 4.0
    lock: bool = True

    def gain(self, rgb: np.ndarray) -> float:
        """The gain for an image (H, W, 3) uint8."""
        lum = rgb[::2, ::2].astype(np.float32) @ np.array([0.299, 0.587, 0.114], dtype=np.float32)
        median = float(np.median(lum))
        if median <= 0.0:
            return self.max_gain
        return float(np.clip(self.target / median, self.min_gain, self.max_gain))

    def tone(self, x: np.ndarray) -> np.ndarray:
        """The tone curve on linear values (any shape, float): identity up to ``knee``, then the roll-off."""
        k, room = np.float32(self.knee), np.float32(255.0 - self.knee)
        return np.where(x <= k, x, k + room * (1.0 - np.exp(-(x - k) / room)))

    def apply(self, rgb: np.ndarray, gain: float | None = None) -> np.ndarray:
        """The exposed image, uint8 (H, W, 3), with ``gain`` (default: metered on ``rgb``)."""
        x = rgb.astype(np.float32) * np.float32(self.gain(rgb) if gain is None else gain)
        return np.clip(np.rint(self.tone(x)), 0, 255).astype(np.uint8)


def intrinsics_from_fovy(width: int, height: int, fovy_deg: float) -> np.ndarray:
    """Pinhole matrix K, shape (3, 3), of a square-pixel camera with vertical field of view ``fovy_deg``.

    The principal point is MuJoCo's: the image centre ``((W - 1) / 2, (H - 1) / 2)``
    for pixel centres at integer coordinates.
    """
    f = (height / 2.0) / np.tan(np.radians(fovy_deg) / 2.0)
    return np.array([[f, 0.0, (width - 1) / 2.0], [0.0, f, (height - 1) / 2.0], [0.0, 0.0, 1.0]])


class OverheadCamera:
    """Renders the World's camera ``name`` (implements :class:`keylfd.robot.Camera`).

    Parameters
    ----------
    handle : WorldHandle
        The World's model and state, its seed (the noise stream's) and the robot's own geoms.
    name : str
        Camera name in the model.
    noise : DepthNoise or None
        None gives the renderer's exact depth.
    exposure : Exposure or None
        None gives the renderer's colours as they are (fixed exposure).

    Attributes
    ----------
    gain : float or None
        The exposure gain held for this scene (None until the first frame, or without ``lock``).
    """

    def __init__(self, handle: WorldHandle, name: str, noise: DepthNoise | None = DepthNoise(),
                 exposure: Exposure | None = Exposure()):
        self.handle = handle
        self.name = name
        self.noise = noise
        self.exposure = exposure
        self.width, self.height = layout.IMAGE_WIDTH, layout.IMAGE_HEIGHT
        self.cam_id = mujoco.mj_name2id(handle.model, mujoco.mjtObj.mjOBJ_CAMERA, name)
        if self.cam_id < 0:
            raise SimulationError(f"no camera named {name!r} in the model")
        try:
            self.renderer = mujoco.Renderer(handle.model, self.height, self.width)
        except Exception as err:  # no GL context: missing EGL/OSMesa, MUJOCO_GL unset on a headless machine
            raise SimulationError(
                f"cannot create the renderer (set MUJOCO_GL=egl on a headless machine): {err}"
            ) from err
        flags = self.renderer.scene.flags
        flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
        flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
        flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = 0
        self._option = mujoco.MjvOption()
        fovy = float(handle.model.cam_fovy[self.cam_id])
        self.intrinsics = intrinsics_from_fovy(self.width, self.height, fovy)
        self.gain: float | None = None
        self.reseed(handle.seed)

    def reseed(self, seed: int) -> None:
        """Restart the noise stream (called by ``World.reset``)."""
        self.rng = np.random.default_rng([int(seed), 0xCA3E7A])

    def unlock_exposure(self) -> None:
        """Meter the exposure again at the next frame and hold it from then on (a new scene's warm-up)."""
        self.gain = None

    def pose(self) -> np.ndarray:
        """Camera-to-robot transform, shape (4, 4), OpenCV axes (x right, y down, z forward)."""
        d = self.handle.data
        m = np.eye(4)
        m[:3, :3] = d.cam_xmat[self.cam_id].reshape(3, 3) @ MJ_TO_CV
        m[:3, 3] = d.cam_xpos[self.cam_id]
        return m

    def render(self) -> tuple[np.ndarray, np.ndarray]:
        """RGB (H, W, 3) uint8 after the exposure; exact depth (H, W), metres along the optical axis.

        The first frame after construction or :meth:`unlock_exposure` meters the gain; with
        ``Exposure.lock`` later frames reuse it.
        """
        w, r = self.handle, self.renderer
        mujoco.mj_kinematics(w.model, w.data)
        mujoco.mj_camlight(w.model, w.data)
        r.update_scene(w.data, camera=self.cam_id, scene_option=self._option)
        rgb = r.render().copy()
        if self.exposure is not None:
            gain = self.gain if self.gain is not None else self.exposure.gain(rgb)
            if self.exposure.lock:
                self.gain = gain
            rgb = self.exposure.apply(rgb, gain)
        r.enable_depth_rendering()
        try:
            depth = r.render().astype(np.float64)
        finally:
            r.disable_depth_rendering()
        return rgb, depth

    def geom_pixels(self, geoms: np.ndarray) -> np.ndarray:
        """Pixels showing any of the geoms (ids), bool (H, W), from the renderer's segmentation image."""
        w, r = self.handle, self.renderer
        r.update_scene(w.data, camera=self.cam_id, scene_option=self._option)
        r.enable_segmentation_rendering()
        try:
            seg = r.render()
        finally:
            r.disable_segmentation_rendering()
        is_geom = seg[:, :, 1] == int(mujoco.mjtObj.mjOBJ_GEOM)
        return is_geom & np.isin(seg[:, :, 0], geoms)

    def self_mask(self) -> np.ndarray:
        """Pixels showing the robot's own links, bool (H, W): the simulator's stand-in for a self-filter."""
        return self.geom_pixels(self.handle.robot_geoms)

    def capture(self) -> Capture:
        """Render, add depth noise, back-project to a robot-frame :class:`PointCloud` with a ``self_mask``."""
        rgb, depth = self.render()
        mask = self.self_mask()
        if self.noise is not None:
            depth = self.noise.apply(depth, float(self.intrinsics[0, 0]), self.rng)
        else:
            depth = np.where(depth > 0, depth, np.nan)
        pose = self.pose()
        cloud = PointCloud.from_rgbd(rgb, depth, self.intrinsics, pose, frame="world", self_mask=mask)
        return Capture(cloud=cloud, rgb=rgb, depth=depth, intrinsics=self.intrinsics.copy(), camera_pose=pose)

    def close(self) -> None:
        self.renderer.close()
