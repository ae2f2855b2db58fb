"""Presentation of the MuJoCo scene: off-screen video (``tetherlab render``) and the viewer.

Moved out of :mod:`tetherlab.solvers.mujoco.method` (issue #9 item 5): the solver simulates,
this module shows. Nothing here sets an environment variable; the MuJoCo GL back-end
(``MUJOCO_GL=egl`` for headless use) is chosen before :mod:`mujoco` is first imported, by the
CLI entry point or the test configuration.

``render`` writes an H.264 ``.mp4`` (imageio with the ffmpeg binary shipped by the
``imageio-ffmpeg`` wheel, a dependency) at 1280×720 by default, or a PNG sequence when the
target is not an ``.mp4``. The camera tracks the cable (it frames the bounding box of the
cable vertices, smoothed from frame to frame, and looks at the cable's plane from the side,
12° from above), a brighter headlight (ambient 0.45, diffuse 0.65) beside the pool's
directional light shows the cable, the water surface and the ROV, the pool walls are faded and
the water surface lightened (in the rendered scene only), and the cable is drawn as a visual
tube about 6 px wide over MuJoCo's own 28 mm flex, which is sub-pixel at this scale.
"""

from __future__ import annotations

import logging
import math
import os
import shutil
import sys
import tempfile
import time as _time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tetherlab.scenario import Scenario

FloatArray = NDArray[np.float64]
log = logging.getLogger(__name__)

#: default video size, px
WIDTH, HEIGHT = 1280, 720
#: colour of the visual cable tube (RGBA, 0–1): a saturated orange, distinct from water and floor
CABLE_RGBA = (1.0, 0.45, 0.05, 1.0)
#: visual tube radius as a share of the framed extent (≈ 6 px across at 1280 px)
_TUBE_SHARE = 0.0035
#: camera elevation, degrees (negative: looking down onto the water surface)
_ELEVATION = -12.0
#: margin around the cable's bounding box in the frame
_MARGIN = 1.25
#: frame-to-frame smoothing of the tracking camera (share of the new target taken per frame)
_SMOOTH = 0.35
#: opacity of the pool walls in the video
_WALL_ALPHA = 0.06
#: opacity of the water surface in the video (the model's 0.25 tints the submerged cable grey)
_WATER_ALPHA = 0.15


@dataclass
class Frame:
    """One rendered frame and what is needed to project world points into it.

    Attributes
    ----------
    image : ndarray (height, width, 3) uint8
        RGB pixels, row 0 at the top.
    time : float
        Scenario time of the frame, s.
    vertices : ndarray (N, 3)
        Cable vertex positions (world), m.
    camera_pos, camera_forward, camera_up : ndarray (3,)
        OpenGL camera of the frame (world frame; forward and up are unit vectors).
    frustum : tuple of float
        (center, width, bottom, top, near) of MuJoCo's ``mjvGLCamera``, m at the near plane
        (width 0: taken from the image aspect ratio).
    """

    image: NDArray[np.uint8]
    time: float
    vertices: FloatArray
    camera_pos: FloatArray
    camera_forward: FloatArray
    camera_up: FloatArray
    frustum: tuple[float, float, float, float, float]

    def project(self, points: FloatArray) -> FloatArray:
        """Pixel coordinates (column, row) of world points; shape (n, 2). NaN behind the camera."""
        p = np.atleast_2d(np.asarray(points, dtype=float)) - self.camera_pos
        f = self.camera_forward / np.linalg.norm(self.camera_forward)
        up = self.camera_up / np.linalg.norm(self.camera_up)
        right = np.cross(f, up)
        xc, yc, zc = p @ right, p @ up, p @ f
        center, width, bottom, top, near = self.frustum
        h, w = self.image.shape[:2]
        half = 0.5 * width if width > 0 else 0.5 * (top - bottom) * w / h
        with np.errstate(divide="ignore", invalid="ignore"):
            xn, yn = xc * near / zc, yc * near / zc
        col = (xn - (center - half)) / (2.0 * half) * w
        row = (top - yn) / (top - bottom) * h
        out = np.stack([col, row], axis=1)
        out[zc <= 0] = np.nan
        return out


def _camera_target(X: FloatArray, fovy_deg: float, aspect: float) -> tuple[FloatArray, float, float]:
    """Look-at point (3,), distance (m) and azimuth (deg) that frame the points X (n, 3) from the side."""
    lo, hi = X.min(axis=0), X.max(axis=0)
    centre = 0.5 * (lo + hi)
    chord = X[0, :2] - X[-1, :2]
    if float(np.linalg.norm(chord)) < 1e-6:
        chord = np.array([1.0, 0.0])
    side = np.array([-chord[1], chord[0]]) / np.linalg.norm(chord)  # horizontal, normal to the cable's plane
    azimuth = math.degrees(math.atan2(side[1], side[0]))
    # half extents seen by the camera: along the chord (horizontal) and vertical
    horiz = float(np.max(np.abs((X[:, :2] - centre[:2]) @ (chord / np.linalg.norm(chord)))))
    vert = 0.5 * float(hi[2] - lo[2])
    half_v = math.radians(fovy_deg) / 2.0
    half_h = math.atan(math.tan(half_v) * aspect)
    dist = _MARGIN * max(horiz / math.tan(half_h), vert / math.tan(half_v), 1.5)
    return centre, dist, azimuth


def _add_tube(scene: Any, X: FloatArray, radius: float) -> None:  # mujoco.MjvScene
    """Append capsules along the polyline X (n, 3) to a MuJoCo scene (visual only)."""
    import mujoco

    rgba = np.array(CABLE_RGBA, dtype=np.float32)
    for a, b in zip(X[:-1], X[1:]):
        if scene.ngeom >= scene.maxgeom:
            return
        g = scene.geoms[scene.ngeom]
        mujoco.mjv_initGeom(g, mujoco.mjtGeom.mjGEOM_CAPSULE, np.zeros(3), np.zeros(3), np.zeros(9), rgba)
        mujoco.mjv_connector(g, mujoco.mjtGeom.mjGEOM_CAPSULE, radius, a, b)
        scene.ngeom += 1


def _style_scene(scene: Any, model: Any) -> None:  # mujoco.MjvScene, mujoco.MjModel
    """Restyle pool geoms in the rendered scene only: walls nearly transparent (they would fill the
    background), the water surface lighter and without a specular highlight (it would wash out the
    cable seen through it)."""
    import mujoco

    def kind(i: int) -> str:
        return (mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, i) or "").split("_", 1)[-1]

    walls = {i for i in range(model.ngeom) if kind(i).startswith("wall")}
    water = {i for i in range(model.ngeom) if kind(i).startswith("water")}
    for j in range(scene.ngeom):
        g = scene.geoms[j]
        if g.objtype != int(mujoco.mjtObj.mjOBJ_GEOM):
            continue
        if g.objid in walls:
            g.rgba[3] = _WALL_ALPHA
        elif g.objid in water:
            g.rgba[3] = _WATER_ALPHA
            g.specular = 0.0
            g.shininess = 0.0


def _light_model(model: Any) -> None:  # mujoco.MjModel
    """A brighter headlight (visual field of the model only; no effect on the dynamics)."""
    model.vis.headlight.ambient[:] = (0.45, 0.45, 0.45)
    model.vis.headlight.diffuse[:] = (0.65, 0.65, 0.65)
    model.vis.headlight.specular[:] = (0.2, 0.2, 0.2)
    model.vis.global_.offwidth = max(int(model.vis.global_.offwidth), WIDTH)
    model.vis.global_.offheight = max(int(model.vis.global_.offheight), HEIGHT)


class _Tracker:
    """The tracking free camera: frames the cable, smoothed from frame to frame."""

    def __init__(self, fovy: float, aspect: float) -> None:
        import mujoco

        self.cam = mujoco.MjvCamera()
        self.cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        self.cam.elevation = _ELEVATION
        self.fovy, self.aspect = fovy, aspect
        self.started = False

    def update(self, X: FloatArray) -> None:
        centre, dist, az = _camera_target(X, self.fovy, self.aspect)
        a = 1.0 if not self.started else _SMOOTH
        self.cam.lookat[:] = (1 - a) * np.asarray(self.cam.lookat) + a * centre
        self.cam.distance = (1 - a) * float(self.cam.distance) + a * dist
        if not self.started:
            self.cam.azimuth = az
        self.started = True


def render_frames(scenario: Scenario, duration: float | None = None, fps: float = 10.0, *, width: int = WIDTH,
                  height: int = HEIGHT, options: dict[str, Any] | None = None) -> Iterator[Frame]:
    """Simulate the MuJoCo scene (method M4) and yield rendered frames off-screen.

    Parameters
    ----------
    scenario : Scenario
    duration : float, optional
        Simulated seconds from t_start (default: the scenario's duration).
    fps : float
        Frames per simulated second (at least one step between frames).
    width, height : int
        Frame size, px.
    options : dict, optional
        Options of the MuJoCo method (``[methods.mujoco]``).

    Yields
    ------
    Frame
        The image (height, width, 3) with the camera and cable vertices of that frame.
    """
    import mujoco

    from tetherlab.solvers.mujoco.method import TetherScene, passive_callback

    scene = TetherScene(scenario, options)
    dt = float(scene.dt)  # the step the scene takes (scenario dt split into substeps)
    total = scenario.simulation.duration - scenario.t_start if duration is None else float(duration)
    n_steps = round(total / dt)
    every = max(1, round(1.0 / (fps * dt)))
    _light_model(scene.model)
    renderer = mujoco.Renderer(scene.model, height, width)
    tracker = _Tracker(float(scene.model.vis.global_.fovy), width / height)
    try:
        with passive_callback(scene.callback):
            scene.forward()
            for k in range(0, n_steps + 1):
                if k > 0:
                    scene.step(scenario.t_start + k * dt)
                if k % every:
                    continue
                if renderer.model is not scene.model:  # rebuilt during pay-out
                    renderer.close()
                    _light_model(scene.model)
                    renderer = mujoco.Renderer(scene.model, height, width)
                X = scene.vertex_positions()
                tracker.update(X)
                renderer.update_scene(scene.data, tracker.cam)
                _style_scene(renderer.scene, scene.model)
                _add_tube(renderer.scene, X, _TUBE_SHARE * float(tracker.cam.distance))
                image = renderer.render().copy()
                gl = renderer.scene.camera[0]
                yield Frame(image, scenario.t_start + k * dt, X.copy(), np.array(gl.pos, dtype=float),
                            np.array(gl.forward, dtype=float), np.array(gl.up, dtype=float),
                            (float(gl.frustum_center), float(gl.frustum_width), float(gl.frustum_bottom),
                             float(gl.frustum_top), float(gl.frustum_near)))
    finally:
        renderer.close()


def _write_png(path: Path, frame: NDArray[np.uint8]) -> None:
    """Write one RGB frame as PNG atomically (matplotlib's writer)."""
    import matplotlib.image as mpimg

    tmp = path.with_name(path.name + ".tmp.png")
    mpimg.imsave(tmp, frame)
    os.replace(tmp, path)


def _write_mp4(out: Path, frames: Iterator[Frame], fps: float) -> Path:
    """Encode frames as H.264 (yuv420p, plays everywhere) into ``out`` atomically."""
    import imageio.v2 as imageio

    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.stem + ".tmp.mp4")
    try:
        with imageio.get_writer(tmp, fps=fps, codec="libx264", quality=8, pixelformat="yuv420p",
                                macro_block_size=16) as w:
            for f in frames:
                w.append_data(f.image)
        os.replace(tmp, out)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return out


def render_to(scenario: Scenario, out: str | Path, duration: float | None = None, fps: float = 10.0, *,
              width: int = WIDTH, height: int = HEIGHT, options: dict[str, Any] | None = None) -> Path:
    """Render the scene to an ``.mp4`` or, for any other target, a folder of PNG frames, atomically.

    Parameters
    ----------
    scenario : Scenario
    out : path
        ``NAME.mp4`` (H.264 through imageio-ffmpeg) or a folder for ``frame_00000.png`` ….
    duration : float, optional
        Simulated seconds (default: the scenario's duration).
    fps : float
        Frames per simulated second (also the video's frame rate).
    width, height : int
        Frame size, px (default 1280×720; multiples of 16 encode without resizing).
    options : dict, optional
        MuJoCo method options.

    Returns
    -------
    Path
        The file or folder written.
    """
    out = Path(out)
    frames = render_frames(scenario, duration, fps, width=width, height=height, options=options)
    if out.suffix.lower() == ".mp4":
        return _write_mp4(out, frames, fps)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmpdir = Path(tempfile.mkdtemp(prefix=out.name + ".", dir=out.parent))
    try:
        for i, f in enumerate(frames):
            _write_png(tmpdir / f"frame_{i:05d}.png", f.image)
        if out.exists():
            shutil.rmtree(out)
        os.replace(tmpdir, out)
    except BaseException:
        shutil.rmtree(tmpdir, ignore_errors=True)
        raise
    return out


def render_cli(args: Any) -> int:
    """``tetherlab render SCENARIO --out P [--duration S] [--fps F]``."""
    from tetherlab.scenario import load_scenario

    sc = load_scenario(args.scenario)
    try:
        path = render_to(sc, args.out, getattr(args, "duration", None), float(getattr(args, "fps", 10.0) or 10.0))
    except Exception as exc:  # noqa: BLE001 - any back-end failure becomes a clear message, no traceback
        sys.stderr.write(f"error: off-screen rendering failed ({type(exc).__name__}: {exc}); "
                         "MUJOCO_GL=egl needs libEGL (Mesa), an .mp4 needs imageio-ffmpeg\n")
        return 1
    sys.stdout.write(f"wrote {path}\n")
    return 0


def view_cli(args: Any) -> int:
    """``tetherlab view SCENARIO``: MuJoCo's passive viewer, or a clear message without a display."""
    from tetherlab.scenario import load_scenario

    if not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY") and sys.platform.startswith("linux"):
        sys.stderr.write("error: no display (DISPLAY is not set); use `tetherlab render SCENARIO --out logs/NAME.mp4`\n")
        return 1
    try:
        import mujoco.viewer
    except Exception as exc:  # noqa: BLE001 - any back-end failure becomes a clear message
        sys.stderr.write(f"error: mujoco.viewer is not available ({exc})\n")
        return 1
    from tetherlab.solvers.mujoco.method import TetherScene, passive_callback

    sc = load_scenario(args.scenario)
    scene = TetherScene(sc)
    dt = float(scene.dt)  # the step the scene takes (scenario dt split into substeps)
    try:
        with passive_callback(scene.callback):
            viewer = mujoco.viewer.launch_passive(scene.model, scene.data)
            k = 0
            t_end = sc.simulation.duration
            while viewer.is_running():
                start = _time.perf_counter()
                if sc.t_start + (k + 1) * dt <= t_end:
                    k += 1
                    model_before = scene.model
                    scene.step(sc.t_start + k * dt)
                    if scene.model is not model_before:  # rebuilt: reopen on the new model
                        viewer.close()
                        viewer = mujoco.viewer.launch_passive(scene.model, scene.data)
                viewer.sync()
                _time.sleep(max(0.0, dt - (_time.perf_counter() - start)))
            viewer.close()
    except Exception as exc:  # noqa: BLE001 - any back-end failure becomes a clear message
        sys.stderr.write(f"error: the viewer failed ({type(exc).__name__}: {exc})\n")
        return 1
    return 0
