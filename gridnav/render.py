"""Headless MuJoCo rendering of views at grid poses.

The GL backend is chosen once, before ``mujoco`` is first imported: MuJoCo reads
``MUJOCO_GL`` at import time. :func:`select_gl` sets it (``egl`` by default) unless the
user already did, and never sets ``PYOPENGL_PLATFORM`` to a different value.
"""

import os

from .errors import GridnavError

GL_BACKENDS = ("egl", "osmesa")


def select_gl(backend: str = "egl") -> str:
    """Set ``MUJOCO_GL`` (and a matching ``PYOPENGL_PLATFORM``) before mujoco is imported."""
    import sys

    if backend not in GL_BACKENDS:
        raise GridnavError(f"unknown GL backend {backend!r}: choose one of {', '.join(GL_BACKENDS)}")
    current = os.environ.get("MUJOCO_GL")
    if "mujoco" in sys.modules:
        if current and current != backend:
            raise GridnavError(f"mujoco was already imported with MUJOCO_GL={current}; "
                               f"cannot switch to {backend} in the same process")
        return current or backend
    os.environ["MUJOCO_GL"] = backend
    os.environ.setdefault("PYOPENGL_PLATFORM", backend)
    if os.environ["PYOPENGL_PLATFORM"] != backend:
        raise GridnavError(f"PYOPENGL_PLATFORM is {os.environ['PYOPENGL_PLATFORM']!r} but MUJOCO_GL is "
                           f"{backend!r}; unset PYOPENGL_PLATFORM or make them agree")
    return backend


class ViewRenderer:
    """Render RGB views of a MuJoCo model from a camera at a given x, y, yaw and height.

    Output contract: :meth:`render` returns a new ``(height, width, 3) uint8`` array. The
    camera looks horizontally along yaw (radians, counter-clockwise from +x) with vertical
    field of view ``fovy_deg``. Shadows are off unless ``shadow_size`` is given (MuJoCo's
    default 4096 shadow map costs about 19x the frame time on a software GL). A context
    manager; :meth:`close` is idempotent.
    """

    def __init__(self, model, width: int, height: int, fovy_deg: float, *, shadow_size: int = 0):
        import mujoco

        self._mujoco = mujoco
        model.vis.global_.fovy = float(fovy_deg)
        model.vis.global_.offwidth = max(int(model.vis.global_.offwidth), int(width))
        model.vis.global_.offheight = max(int(model.vis.global_.offheight), int(height))
        model.vis.quality.shadowsize = int(shadow_size)
        self.model = model
        self.data = mujoco.MjData(model)
        mujoco.mj_forward(model, self.data)
        try:
            self._renderer = mujoco.Renderer(model, int(height), int(width))
        except Exception as error:  # GL context creation failed: say what was tried
            raise GridnavError(f"could not create a {os.environ.get('MUJOCO_GL', 'default')} GL context for "
                               f"rendering ({error}); install Mesa's EGL (libegl1) or OSMesa (libosmesa6)") from None
        self._camera = mujoco.MjvCamera()
        self._camera.type = mujoco.mjtCamera.mjCAMERA_FREE
        self._camera.distance = 1e-3
        self._camera.elevation = 0.0

    def render(self, x: float, y: float, yaw: float, height_m: float):
        """(H, W, 3) uint8 view from (x, y, height_m) looking along ``yaw``."""
        import numpy as np

        cam = self._camera
        cam.lookat[:] = (x, y, height_m)
        cam.azimuth = float(np.degrees(yaw))
        self._renderer.update_scene(self.data, cam)
        return self._renderer.render()

    def close(self):
        renderer, self._renderer = getattr(self, "_renderer", None), None
        if renderer is not None:
            renderer.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
