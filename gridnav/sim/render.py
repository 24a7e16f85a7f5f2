"""Headless MuJoCo rendering of views at grid poses.

The GL backend is chosen once, before ``mujoco`` is first imported, since MuJoCo reads
``MUJOCO_GL`` at import time: :func:`select_gl` sets it (``auto`` probes EGL, then OSMesa,
each in a short subprocess) unless the user already set it, and sets ``PYOPENGL_PLATFORM``
only to the same value, never to a different one.
"""

import contextlib
import os
import subprocess
import sys

from gridnav.errors import GridnavError, one_line

GL_BACKENDS = ("egl", "osmesa")
GL_CHOICES = ("auto",) + GL_BACKENDS
#: Shadow map size used when shadows are on; MuJoCo's default, 4096, is far slower on
#: Mesa's software GL (``tools/bench_render.py --shadows`` measures the 256 map's cost).
SHADOW_SIZE = 256
#: A depth this close to the far clipping plane is no geometry (stored as inf).
FAR_FRACTION = 0.999
_PROBE = "import mujoco; c = mujoco.GLContext(8, 8); c.make_current(); c.free(); print('ok')"
_INSTALL_HINT = ("install Mesa's EGL (Debian: libegl1 libgl1-mesa-dri) or OSMesa (Debian: libosmesa6), "
                 "or pick a backend that works with --gl")


#: The library each headless backend loads, and the Debian packages that bring it.
GL_LIBRARIES = {"egl": ("EGL", "libegl1 libgl1-mesa-dri"), "osmesa": ("OSMesa", "libosmesa6")}


def missing_gl_library(backend: str) -> str | None:
    """"libX is not installed (Debian: apt-get install P)" when the library the headless
    ``backend`` loads cannot be found here; else None."""
    import ctypes.util

    library, package = GL_LIBRARIES.get(backend, (None, None))
    if library and ctypes.util.find_library(library) is None:
        return f"lib{library} is not installed (Debian: apt-get install {package})"
    return None


def probe_gl(backend: str) -> str | None:
    """None when ``backend`` can create a GL context here, else the reason, as a user reads it:
    the missing library and its package when it is not installed, else the probe's error (the
    first one, not the noise of the clean-up after it). Tried in a subprocess."""
    missing = missing_gl_library(backend)
    if missing:
        return missing
    env = dict(os.environ, MUJOCO_GL=backend, PYOPENGL_PLATFORM=backend)
    try:
        result = subprocess.run([sys.executable, "-c", _PROBE], env=env, capture_output=True, text=True, timeout=120)
    except subprocess.TimeoutExpired:
        return "timed out creating a context"
    if result.returncode == 0 and result.stdout.strip() == "ok":
        return None
    return _first_error(result.stderr or result.stdout) or f"exit status {result.returncode}"


def _first_error(text: str) -> str | None:
    """The first ``SomeError: message`` line of a traceback's output, before any "Exception
    ignored" clean-up report (a failed context's destructor raises a second, unrelated error)."""
    head = text.split("Exception ignored")[0]
    errors = [line.strip() for line in head.splitlines() if line and not line.startswith(" ")
              and ":" in line and line.split(":")[0].rsplit(".", 1)[-1].endswith(("Error", "Exception"))]
    if errors:
        return errors[0]
    lines = [line.strip() for line in text.strip().splitlines() if line.strip()]
    return lines[-1] if lines else None


def select_gl(backend: str = "auto") -> str:
    """Set ``MUJOCO_GL`` for this process before mujoco is imported; returns the backend used."""
    if backend not in GL_CHOICES:
        raise GridnavError(f"unknown GL backend {backend!r}: choose one of {', '.join(GL_CHOICES)}")
    current = os.environ.get("MUJOCO_GL")
    if current is not None and current.lower() not in GL_BACKENDS + ("glfw",):
        raise GridnavError(f"the environment variable MUJOCO_GL is {current!r}; MuJoCo takes egl or osmesa headless "
                           f"(or glfw with a display): set one of those, or unset it to let gridnav choose")
    if "mujoco" in sys.modules:
        if backend != "auto" and current != backend:
            raise GridnavError(f"mujoco was already imported with MUJOCO_GL={current}; cannot switch to "
                               f"{backend} in the same process")
        return current or "default"
    if backend == "auto":
        if current:
            backend = current  # the user's choice wins
        else:
            tried = []
            for candidate in GL_BACKENDS:
                reason = probe_gl(candidate)
                if reason is None:
                    backend = candidate
                    break
                tried.append(f"{candidate}: {reason}")
            else:
                raise GridnavError("no headless GL backend works here (tried " + "; ".join(tried) + "); "
                                   + _INSTALL_HINT)
    platform = os.environ.get("PYOPENGL_PLATFORM")
    if platform and platform != backend:
        raise GridnavError(f"PYOPENGL_PLATFORM is {platform!r} but the GL backend is {backend!r}; "
                           f"unset PYOPENGL_PLATFORM or make the two agree")
    os.environ["MUJOCO_GL"] = backend
    if backend in GL_BACKENDS:
        os.environ["PYOPENGL_PLATFORM"] = backend
    return backend


def import_mujoco():
    """``mujoco``, imported after a headless GL backend was chosen (:func:`select_gl`), since
    MuJoCo fixes its backend at import: importing it first to load a scene would otherwise
    leave it on its default (glfw, which needs a display) and break rendering later in the
    same process. Where no headless backend works, mujoco is imported all the same (loading
    and planning a scene need no GL; rendering then says what is missing)."""
    if "mujoco" not in sys.modules:
        with contextlib.suppress(GridnavError):
            select_gl("auto")
    import mujoco

    return mujoco


class ViewRenderer:
    """Render views of a MuJoCo model from a camera at x, y, yaw and a height.

    Output contract: :meth:`render` returns a new ``(height, width, 3) uint8`` RGB array,
    :meth:`render_depth` a ``(height, width) float32`` depth in metres (planar: along the
    optical axis; ``inf`` where no geometry is within the far plane, as REP 117 writes "no
    return"), :meth:`render_segmentation` MuJoCo's ``(height, width, 2) int32`` object id
    and type per pixel (-1 for nothing). The camera
    looks horizontally along yaw (radians, counter-clockwise from +x) with vertical field
    of view ``fovy_deg``. gridnav overrides three of the scene's visual settings, and only
    these: the offscreen buffer grows to fit the image, the shadow map is 0 (off) or
    :data:`SHADOW_SIZE`, and multisampling is off. A context manager; :meth:`close` is
    idempotent.
    """

    def __init__(self, model, width: int, height: int, fovy_deg: float, *, shadows: bool = False):
        import mujoco

        model.vis.global_.fovy = float(fovy_deg)
        model.vis.global_.offwidth = max(int(model.vis.global_.offwidth), int(width))
        model.vis.global_.offheight = max(int(model.vis.global_.offheight), int(height))
        model.vis.quality.shadowsize = SHADOW_SIZE if shadows else 0
        model.vis.quality.offsamples = 0
        self.model = model
        self.data = mujoco.MjData(model)
        mujoco.mj_forward(model, self.data)
        self._renderer = None
        try:
            self._renderer = mujoco.Renderer(model, int(height), int(width))
        except Exception as error:  # GL context creation failed: say what was tried, and why, as probe_gl does
            backend = os.environ.get("MUJOCO_GL", "default")
            reason = missing_gl_library(backend) or _one_line(error)
            raise GridnavError(f"could not create a GL context with {backend} ({reason}); {_INSTALL_HINT}") from None
        self._camera = mujoco.MjvCamera()
        self._camera.type = mujoco.mjtCamera.mjCAMERA_FREE
        self._camera.distance = 1e-3  # the camera sits at lookat, looking along azimuth
        self._camera.elevation = 0.0
        self._mode = "rgb"

    def _switch(self, mode: str):
        """Put MuJoCo's renderer in ``mode`` (rgb, depth or segmentation)."""
        if mode == self._mode:
            return
        renderer = self._renderer
        {"depth": renderer.disable_depth_rendering, "segmentation": renderer.disable_segmentation_rendering,
         "rgb": lambda: None}[self._mode]()
        {"depth": renderer.enable_depth_rendering, "segmentation": renderer.enable_segmentation_rendering,
         "rgb": lambda: None}[mode]()
        self._mode = mode

    def refresh(self):
        """Recompute the scene's kinematics after its model changed (lights moved: appearance
        randomisation), before the next render."""
        import mujoco

        mujoco.mj_kinematics(self.model, self.data)

    def _place(self, x, y, yaw, height_m):
        import math

        cam = self._camera
        cam.lookat[:] = (x, y, height_m)
        cam.azimuth = math.degrees(yaw)
        self._renderer.update_scene(self.data, cam)

    def render(self, x: float, y: float, yaw: float, height_m: float, out=None):
        """(H, W, 3) uint8 view from (x, y, height_m) looking along ``yaw`` (into ``out`` if given)."""
        self._switch("rgb")
        self._place(x, y, yaw, height_m)
        return self._renderer.render(out=out)

    def render_depth(self, x: float, y: float, yaw: float, height_m: float, out=None):
        """(H, W) float32 depth in metres from the same camera (into ``out`` if given)."""
        self._switch("depth")
        self._place(x, y, yaw, height_m)
        import numpy as np  # here, not at the top: the CLI's --help imports this module

        depth = self._renderer.render(out=out)
        far = self.model.vis.map.zfar * self.model.stat.extent
        depth[depth >= FAR_FRACTION * far] = np.inf  # the far plane: nothing there
        return depth

    def render_segmentation(self, x: float, y: float, yaw: float, height_m: float, out=None):
        """(H, W, 2) int32 object id and type (``mjtObj``) per pixel, -1 where nothing is drawn."""
        self._switch("segmentation")
        self._place(x, y, yaw, height_m)
        return self._renderer.render(out=out)

    def close(self):
        renderer, self._renderer = self._renderer, None
        if renderer is not None:
            renderer.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _one_line(error) -> str:
    return one_line(error)[:300] or type(error).__name__
