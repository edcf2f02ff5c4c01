"""MuJoCo for our envs, with a headless OpenGL backend chosen when an env module is first used.

MuJoCo reads ``MUJOCO_GL`` once, when the ``mujoco`` package is imported. Importing the plugin
(``import lerobot_policy_lpaf``) never imports mujoco and never touches the environment: only the env
modules (``scene``, ``base``, ``pusht3d``, ``buttons3d``, ``experts``), which gymnasium imports when one of our
envs is created, import mujoco from here, and importing this module is what chooses the backend. Vector-env worker processes create their env the same
way, so they make the same choice.

The choice, when ``mujoco`` is not imported yet and ``MUJOCO_GL`` is unset: ``egl`` when libEGL is installed,
else ``osmesa`` when libOSMesa is installed, else MuJoCo's own default. No GL call is made here (initialising
EGL before other native libraries load can crash them); a renderer that cannot be created raises with
:func:`renderer_error_hint`, which names the variable to set.
"""

from __future__ import annotations

import ctypes.util
import os
import sys


def choose_gl_backend() -> str | None:
    """The headless backend the installed libraries allow: egl, else osmesa, else None (MuJoCo's default)."""
    if ctypes.util.find_library("EGL"):
        return "egl"
    if ctypes.util.find_library("OSMesa"):
        return "osmesa"
    return None


def _set_gl_backend() -> None:
    """Set ``MUJOCO_GL`` to :func:`choose_gl_backend` unless the user set it or mujoco is imported already (its
    backend is fixed then)."""
    if "mujoco" not in sys.modules and "MUJOCO_GL" not in os.environ:
        backend = choose_gl_backend()
        if backend is not None:
            os.environ["MUJOCO_GL"] = backend
            if backend == "osmesa":
                os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")


def renderer_error_hint() -> str:
    """What to tell a user whose MuJoCo renderer could not be created."""
    backend = os.environ.get("MUJOCO_GL") or "MuJoCo's default (glfw)"
    return (
        f"MuJoCo could not create an OpenGL context with backend {backend!r}. On a headless machine install "
        "EGL (Debian/Ubuntu: libegl1 libgl1-mesa-dri) or OSMesa (libosmesa6) and set MUJOCO_GL=egl or "
        "MUJOCO_GL=osmesa before starting Python."
    )


_set_gl_backend()
import mujoco  # noqa: E402  (after the backend is chosen)
import mujoco.rollout as mujoco_rollout  # noqa: E402

__all__ = ["choose_gl_backend", "mujoco", "mujoco_rollout", "renderer_error_hint"]
