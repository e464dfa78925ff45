"""The robot's camera rendered offscreen: the JPEGs of ``/cam0``, and the check ``twin doctor`` makes.

MuJoCo renders through an OpenGL backend chosen by ``MUJOCO_GL`` when ``mujoco`` is first imported:
``egl`` renders headless (on a GPU, or on the CPU with Mesa's EGL: ``apt-get install libegl1 libegl-mesa0
libgl1-mesa-dri``), ``osmesa`` on the CPU, unset means GLFW, which needs a display. A failure to make the GL
context is reported as such (`RenderError.setup`), with what to install; any other failure keeps its
own cause, so a bug is never blamed on OpenGL.
"""

from __future__ import annotations

import io
import os
import time
import warnings
from typing import Any

import numpy as np

from twin.robot.sim import CAMERA

GL_PACKAGES = "libegl1 libegl-mesa0 libgl1-mesa-dri"
"""Debian/Ubuntu packages of Mesa's EGL: offscreen rendering on the CPU, no display needed."""
GL_HINT = f"install Mesa's EGL (apt-get install {GL_PACKAGES}) and set MUJOCO_GL=egl"
SIZE = (320, 240)
"""Width and height of a camera image in [px] (``/cam0``; QVGA, as it has always been served)."""
JPEG_QUALITY = 85
HIDDEN = ("front_visual",)
"""Geoms the camera does not draw: the orange heading mark on the top plate is there for people looking at
the model (the real robot has none); 3-9 cm in front of the lens it would fill the lower third of the
image, and being coplanar with the plate it flickers there."""

PLAIN_OFF = ("mjRND_SHADOW", "mjRND_REFLECTION", "mjRND_SKYBOX")
"""What a ``plain`` renderer leaves out."""


class RenderError(Exception):
    """Rendering failed. ``setup``: this machine lacks something (an OpenGL backend, Pillow) and every
    frame will fail alike until it is installed; False: the model or the call is wrong."""

    def __init__(self, message: str, *, setup: bool) -> None:
        super().__init__(message)
        self.setup = setup


def gl_backend() -> str:
    """The OpenGL backend MuJoCo takes in this process: ``MUJOCO_GL``, or ``glfw`` when it is unset."""
    return os.environ.get("MUJOCO_GL", "").strip().lower() or "glfw"


def _backend_text() -> str:
    v = os.environ.get("MUJOCO_GL", "").strip()
    return f"MUJOCO_GL={v}" if v else "MUJOCO_GL unset: GLFW, which needs a display"


class CameraRenderer:
    """Renders camera ``camera`` of a compiled model at ``size`` (width, height [px]).

    The GL context is made by the first frame and belongs to the thread that made it: call every method
    from that one thread. It takes ``model`` over (the `HIDDEN` geoms become transparent in it): give it a
    copy of a model that steps. ``plain``: no shadows, reflections or skybox (`PLAIN_OFF`), what the
    marker fixes render: on Mesa's CPU renderer the shadow pass alone is 3/4 of a frame (640 × 480: 69 ms
    with them, 15 ms without), and the detector's adaptive threshold does not need them.
    """

    def __init__(self, model: Any, size: tuple[int, int] = SIZE, camera: str = CAMERA, *,
                 plain: bool = False) -> None:  # fmt: skip
        import mujoco

        if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera) < 0:
            raise RenderError(f"the model has no camera named {camera!r}", setup=False)
        for name in HIDDEN:
            if (g := mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, name)) >= 0:
                model.geom_rgba[g, 3] = 0.0  # MuJoCo does not draw a geom of alpha 0
        self.model = model
        self.data = mujoco.MjData(model)
        self.size = size
        self.camera = camera
        self.plain = plain
        self._renderer: Any = None

    def _context(self) -> Any:
        if self._renderer is None:
            import mujoco

            w, h = self.size
            renderer = getattr(mujoco, "Renderer", None)
            # a GL library's warnings (e.g. GLFW's "failed to open display") go into the error, not
            # onto a server's stderr, where they would stand before its address line
            with warnings.catch_warnings(record=True) as said:
                warnings.simplefilter("always")
                try:
                    if renderer is None:
                        raise ImportError("mujoco.Renderer is missing: its rendering module did not import")
                    self._renderer = renderer(self.model, height=h, width=w)
                except ValueError as e:  # the size against the model's offscreen buffer: not a GL problem
                    raise RenderError(f"camera image {w}×{h}: {e}", setup=False) from e
                except Exception as e:
                    gl_said = "; ".join(dict.fromkeys(str(m.message) for m in said))
                    raise RenderError(
                        f"no OpenGL context for offscreen rendering ({_backend_text()}; "
                        f"{type(e).__name__}: {e}{'; the GL library said: ' + gl_said if gl_said else ''}); "
                        f"{GL_HINT}",
                        setup=True,
                    ) from e
        return self._renderer

    def frame(
        self, qpos: np.ndarray, mocap_pos: np.ndarray | None = None, mocap_quat: np.ndarray | None = None
    ) -> np.ndarray:
        """The camera's RGB image (height × width × 3, uint8) of the scene at ``qpos`` (and the mocap
        bodies' poses: moving obstacles, other robots)."""
        import mujoco

        r = self._context()
        d = self.data
        d.qpos[:] = qpos
        if mocap_pos is not None and self.model.nmocap:
            d.mocap_pos[:] = mocap_pos
            d.mocap_quat[:] = mocap_quat
        mujoco.mj_kinematics(self.model, d)
        mujoco.mj_camlight(self.model, d)
        r.update_scene(d, camera=self.camera)
        if self.plain:
            for flag in PLAIN_OFF:
                r.scene.flags[getattr(mujoco.mjtRndFlag, flag)] = False
        return r.render()

    def jpeg(self, qpos: np.ndarray, mocap_pos: np.ndarray | None = None,
             mocap_quat: np.ndarray | None = None) -> bytes:  # fmt: skip
        """`frame` encoded as a JPEG."""
        try:
            from PIL import Image
        except ImportError as e:
            raise RenderError("JPEG encoding needs Pillow: pip install pillow", setup=True) from e
        buf = io.BytesIO()
        img = Image.fromarray(self.frame(qpos, mocap_pos, mocap_quat))
        img.save(buf, format="JPEG", quality=JPEG_QUALITY)
        return buf.getvalue()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


def gl_renderer_name() -> str | None:
    """The current GL context's renderer (e.g. ``llvmpipe``: Mesa on the CPU), None if unknown."""
    try:
        from OpenGL import GL

        name = GL.glGetString(GL.GL_RENDERER)
    except Exception:  # PyOpenGL missing or no current context: the name is only informative
        return None
    return name.decode(errors="replace") if isinstance(name, bytes) else None


def selftest(size: tuple[int, int] = (64, 48)) -> dict[str, Any]:
    """Render one small frame of the twin's scene from the robot's camera, in this process.

    Returns ``ok`` (a frame came back and is not one flat colour), ``backend``, ``renderer`` (the GL
    renderer's name), ``seconds`` (context + first frame) and, on failure, ``error`` and ``setup``.
    """
    from twin.robot.sim import Twin

    out: dict[str, Any] = {"backend": gl_backend(), "size": list(size)}
    twin = Twin()
    cam: CameraRenderer | None = None
    t0 = time.perf_counter()
    try:
        cam = CameraRenderer(twin.model, size)
        img = cam.frame(twin.data.qpos)
        out["renderer"] = gl_renderer_name()
        out["ok"] = bool(img.shape == (size[1], size[0], 3) and np.ptp(img.reshape(-1, 3), axis=0).max() > 0)
        if not out["ok"]:
            out["error"] = "the frame came back as one flat colour"
    except RenderError as e:
        out.update(ok=False, error=str(e), setup=e.setup)
    except Exception as e:  # what a user must see is the cause, whatever it is
        out.update(ok=False, error=f"{type(e).__name__}: {e}", setup=False)
    finally:
        if cam is not None:
            cam.close()
    out["seconds"] = time.perf_counter() - t0
    return out
