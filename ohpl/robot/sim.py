"""The PyBullet client: one DIRECT connection, the renderer and the three lights.

``renderer="egl"`` loads pybullet's eglRenderer plugin (on CPU it runs on Mesa's llvmpipe);
``"tiny"`` uses TinyRenderer; ``"auto"`` tries EGL and falls back to tiny. Once the plugin is
loaded every ``getCameraImage`` of the client goes to it, so ``Sim.renderer`` records what
actually draws the images.

A process forked from one that had started EGL cannot use it (llvmpipe's state does not survive
a fork: rendering there hangs): there ``"auto"`` falls back to tiny and ``"egl"`` is refused
(``ReachEnv`` starts EGL only at its first reset or render, so that the env that
``gymnasium.vector.AsyncVectorEnv`` builds before it forks its workers starts none).

Lights are directions towards the light in the world frame (the camera looks along +x, its left
is +y). With pybullet's default coefficients the direction hardly changes the shading, so the
ambient term is low and the diffuse term high: the lit side of the object is clearly brighter.

Neither renderer casts shadows: TinyRenderer is asked for none (2.4x faster), and the EGL plugin,
which ignores that request, has its shadow-map pass switched off (``egl_shadows``: 2x faster).
The shadows were faint in the hand-eye view; the light direction still shades every surface.
"""

from __future__ import annotations

import os
import pkgutil
import warnings

import numpy as np

from ohpl.robot.bullet import BulletClient, p, pybullet_data, quiet  # noqa: F401
from ohpl.robot.egl_shadows import disable_shadow_map

RENDERERS = ("auto", "egl", "tiny")

LIGHTS = {
    "left": (-0.35, 1.0, 0.5),
    "right": (-0.35, -1.0, 0.5),
    "above": (-0.4, 0.0, 1.0),
}
LIGHT_COEFFS = {"lightAmbientCoeff": 0.2, "lightDiffuseCoeff": 0.9, "lightSpecularCoeff": 0.1}


def check_choice(kind: str, value, valid) -> None:
    if value not in valid:
        raise ValueError(f"unknown {kind} {value!r}; valid: {', '.join(map(str, valid))}")


class Sim:
    """A DIRECT PyBullet client with a chosen renderer; ``render`` draws one camera image."""

    _egl_client: int | None = None
    _egl_started = False  # this process loaded the plugin (its forked children cannot)
    _egl_forked = False  # this process was forked from one that had

    def __init__(self, renderer: str = "auto"):
        check_choice("renderer", renderer, RENDERERS)
        self.client = p.connect(p.DIRECT)
        self.bullet = BulletClient(self.client)  # every call below and in the scene goes to this client
        self.bullet.setAdditionalSearchPath(pybullet_data.getDataPath())
        self.renderer = "tiny"
        if renderer != "tiny":
            if self._load_egl():
                self.renderer = "egl"
            elif renderer == "egl":
                self.close()
                raise ValueError(self.egl_unavailable())

    @staticmethod
    def egl_possible() -> bool:
        """Whether a new client could load the plugin now (a found plugin, no other EGL client open
        in this process, and not a process forked from one that had started EGL)."""
        # Two EGL clients in one process crash on render: the second one falls back.
        return pkgutil.get_loader("eglRenderer") is not None and Sim._egl_client is None and not Sim._egl_forked

    @staticmethod
    def egl_unavailable() -> str:
        if Sim._egl_forked:
            return ("renderer 'egl' unavailable: this process was forked from one that had started EGL; "
                    "start it with spawn (gymnasium: vector_kwargs={'context': 'spawn'})")
        return ("renderer 'egl' unavailable: the eglRenderer plugin did not load, or another "
                "EGL client is open in this process (close it first)")

    def _load_egl(self) -> bool:
        loader = pkgutil.get_loader("eglRenderer")
        if self.client is None or not self.egl_possible():
            return False
        Sim._egl_started = True
        with quiet((1, 2)):  # the plugin reports its device on stderr
            ok = self.bullet.loadPlugin(loader.get_filename(), "_eglRendererPlugin") >= 0
        if ok:
            Sim._egl_client = self.client
            if not disable_shadow_map(loader.get_filename()):
                warnings.warn("could not switch off the EGL plugin's shadow-map pass (unknown pybullet build): "
                              "EGL images keep cast shadows and take about twice as long", stacklevel=3)
        return ok

    def render(self, width, height, view, projection, light="left", segmentation=False):
        """RGB uint8 image (and the body-id mask if ``segmentation``) lit from ``light``."""
        check_choice("light", light, tuple(LIGHTS))
        flags = 0 if segmentation else p.ER_NO_SEGMENTATION_MASK
        with quiet():
            _, _, rgba, _, seg = self.bullet.getCameraImage(
                width, height, view, projection,
                lightDirection=LIGHTS[light], shadow=0, flags=flags,
                renderer=p.ER_BULLET_HARDWARE_OPENGL if self.renderer == "egl" else p.ER_TINY_RENDERER,
                **LIGHT_COEFFS,
            )
        rgb = np.asarray(rgba, dtype=np.uint8).reshape(height, width, 4)[:, :, :3].copy()
        if not segmentation:
            return rgb
        return rgb, np.asarray(seg, dtype=np.int32).reshape(height, width)

    @staticmethod
    def _after_fork_in_child() -> None:
        Sim._egl_forked = Sim._egl_forked or Sim._egl_started
        Sim._egl_client = None

    def close(self) -> None:
        if self.client is not None and self.bullet.isConnected():
            with quiet():
                self.bullet.disconnect()
        if Sim._egl_client == self.client:
            Sim._egl_client = None
        self.client = None

    def __del__(self):
        try:
            self.close()
        except Exception:  # interpreter shutdown
            pass


os.register_at_fork(after_in_child=Sim._after_fork_in_child)
