"""Headless MuJoCo rendering shared by every gym_ptp environment.

Observation images are small (48x48), so shadows, reflections and multisampling are
switched off: a frame then costs well under a millisecond on one core with Mesa EGL.
"""

from __future__ import annotations

import atexit
import functools
import os
import weakref

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402


class OffscreenRenderer:
    """A ``mujoco.Renderer`` for one camera with observation-friendly settings.

    :param model: the MuJoCo model to draw.
    :param height: image height in pixels.
    :param width: image width in pixels.
    :param camera: name of the camera in ``model``.
    :param hidden_groups: geom groups that are not drawn (for example goal markers that
        must not appear in observation images).
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        height: int,
        width: int,
        camera: str,
        hidden_groups: tuple[int, ...] = (),
    ) -> None:
        self.renderer = mujoco.Renderer(model, height=height, width=width)
        _hook_exit()
        _OPEN_RENDERERS.add(self)
        self.renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
        self.renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False
        self.camera = camera
        self.option = mujoco.MjvOption()
        for group in hidden_groups:
            self.option.geomgroup[group] = 0

    def render(self, data: mujoco.MjData) -> np.ndarray:
        """Draw ``data`` and return a fresh (height, width, 3) uint8 array."""
        self.renderer.update_scene(data, camera=self.camera, scene_option=self.option)
        return self.renderer.render()

    def close(self) -> None:
        """Free the renderer's GL objects in its own context. ``Renderer.close`` frees them
        in whichever context is current, which after another env was made is that env's:
        the names coincide, so it deleted the live env's framebuffer, and that env's
        frames went wrong (measured: the same state drawn differently by two envs of one
        process once an earlier env was garbage-collected)."""
        gl_context = getattr(self.renderer, "_gl_context", None)  # None once closed
        if gl_context is not None and hasattr(gl_context, "make_current"):
            gl_context.make_current()
        self.renderer.close()
        if _OPEN_RENDERERS is not None:  # None while the interpreter tears modules down
            _OPEN_RENDERERS.discard(self)

    def __del__(self) -> None:
        # before the Renderer's own __del__, which would free in the current context
        if hasattr(self, "renderer"):
            self.close()


#: renderers not closed yet (an env nobody closed holds one until the interpreter exits)
_OPEN_RENDERERS: weakref.WeakSet[OffscreenRenderer] = weakref.WeakSet()


def _close_open_renderers() -> None:
    """Close the renderers still open at exit while MuJoCo's GL bindings can free them:
    left to the garbage collector after those are torn down, each prints an ignored
    ``AttributeError`` from ``Renderer.__del__``."""
    for renderer in list(_OPEN_RENDERERS):
        renderer.close()


@functools.cache
def _hook_exit() -> None:
    """Register :func:`_close_open_renderers`, once (cached), after the first
    ``mujoco.Renderer`` exists: exit hooks run last-registered first, and MuJoCo registers
    the GL display's teardown when it makes its first context, so ours must come after it
    to run before."""
    atexit.register(_close_open_renderers)


def check_headless_gl() -> None:
    """Render one frame offscreen; raises if no headless OpenGL context can be made."""
    model = mujoco.MjModel.from_xml_string(
        "<mujoco><worldbody><camera name='c' pos='0 0 1'/>"
        "<geom type='sphere' size='0.1'/></worldbody></mujoco>"
    )
    renderer = OffscreenRenderer(model, 8, 8, camera="c")
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    image = renderer.render(data)
    renderer.close()
    if image.shape != (8, 8, 3):
        raise RuntimeError(f"headless rendering returned shape {image.shape}")
