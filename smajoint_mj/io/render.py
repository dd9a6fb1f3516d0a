"""MuJoCo's offscreen renderer, headless (no display, no GPU): for ``--video`` and the docs' screenshots.

Nothing is set at import: :func:`make_renderer` picks the OpenGL backend when it is called (the
one ``MUJOCO_GL`` chose, else EGL, else OSMesa), so importing this module changes no environment.
"""
from __future__ import annotations

import io
import os

import mujoco
import numpy as np

VIDEO_SIZE = (320, 240)


def make_renderer(model: mujoco.MjModel, width: int, height: int) -> mujoco.Renderer:
    """mujoco.Renderer, headless: the backend MUJOCO_GL chose, else EGL, else OSMesa."""
    from mujoco.rendering.classic import gl_context

    saved = getattr(gl_context, "GLContext", None)
    chosen = getattr(saved, "__module__", "")
    errors = []
    # GLFW without a display aborts the process (not an exception): never try it headless.
    if saved is not None and not (chosen.endswith("glfw") and not os.environ.get("DISPLAY")):
        try:
            return mujoco.Renderer(model, height, width)
        except Exception as first:  # noqa: BLE001
            errors.append(f"{chosen}: {first}")
    for backend in ("egl", "osmesa"):
        try:
            gl_context.GLContext = __import__(f"mujoco.{backend}", fromlist=["GLContext"]).GLContext
            return mujoco.Renderer(model, height, width)
        except Exception as err:  # noqa: BLE001
            errors.append(f"{backend}: {err}")
        finally:
            gl_context.GLContext = saved
    raise RuntimeError("no headless OpenGL for --video (" + "; ".join(errors) +
                       "); install libegl1 (EGL) or libosmesa6 (OSMesa)")


class CameraFrames:
    """Small, cheap JPEG frames from MuJoCo's offscreen renderer: shadows, reflections, multisampling off.

    ``camera`` is a model camera's name, or None for a free camera framing the joint from the
    front-left (the hinge axis is y: looking along it shows the pulley turn). The SMA tendons
    are coloured by temperature as in the 3D view.
    """

    FREE_CAMERA = {"lookat": (0.0, 0.0, 0.105), "distance": 0.25, "azimuth": 115.0, "elevation": -12.0}

    def __init__(self, model: mujoco.MjModel, size=VIDEO_SIZE, camera: str | None = None, quality: int = 80):
        self.model = model
        model.vis.quality.offsamples = 0
        self.width, self.height = size
        self.data = mujoco.MjData(model)
        if camera is not None:
            self.camera: int | mujoco.MjvCamera = model.camera(camera).id
            self.name = camera
        else:
            cam = mujoco.MjvCamera()
            cam.type = mujoco.mjtCamera.mjCAMERA_FREE
            cam.lookat[:] = self.FREE_CAMERA["lookat"]
            cam.distance = self.FREE_CAMERA["distance"]
            cam.azimuth, cam.elevation = self.FREE_CAMERA["azimuth"], self.FREE_CAMERA["elevation"]
            self.camera, self.name = cam, "mujoco"
        self.quality = quality
        self._renderer: mujoco.Renderer | None = None

    def jpeg(self, qpos: np.ndarray, tendon_rgba: dict[int, np.ndarray] | None = None) -> bytes:
        from PIL import Image

        if self._renderer is None:
            self._renderer = make_renderer(self.model, self.width, self.height)
            flags = self._renderer.scene.flags
            flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
            flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False
        for t, rgba in (tendon_rgba or {}).items():
            self.model.tendon_rgba[t] = rgba
        self.data.qpos[:] = qpos
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_comPos(self.model, self.data)
        mujoco.mj_tendon(self.model, self.data)
        mujoco.mj_camlight(self.model, self.data)
        self._renderer.update_scene(self.data, camera=self.camera)
        buf = io.BytesIO()
        Image.fromarray(self._renderer.render()).save(buf, format="JPEG", quality=self.quality)
        return buf.getvalue()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


