"""Pick a headless OpenGL backend for MuJoCo before ``mujoco`` is imported.

MuJoCo reads ``MUJOCO_GL`` once, when the ``mujoco`` package is imported. The env modules import this module
first, so users and vector-env worker processes (which re-import the env module) never need to set anything:

- ``MUJOCO_GL`` already set by the user: left alone.
- otherwise ``egl`` when an EGL device can be initialised (checked with a cheap ``ctypes`` probe, no OpenGL
  context is created), else ``osmesa`` when libOSMesa is installed, else nothing (MuJoCo's own default).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import sys

_EGL_PLATFORM_DEVICE_EXT = 0x313F


def _egl_works() -> bool:
    """True when libEGL loads and its first device initialises (what ``mujoco.egl`` will do)."""
    try:
        egl = ctypes.CDLL("libEGL.so.1")
        egl.eglGetProcAddress.restype = ctypes.c_void_p
        egl.eglGetProcAddress.argtypes = [ctypes.c_char_p]
        query_addr = egl.eglGetProcAddress(b"eglQueryDevicesEXT")
        display_addr = egl.eglGetProcAddress(b"eglGetPlatformDisplayEXT")
        if not query_addr or not display_addr:
            return False
        query_devices = ctypes.CFUNCTYPE(
            ctypes.c_uint, ctypes.c_int, ctypes.POINTER(ctypes.c_void_p), ctypes.POINTER(ctypes.c_int)
        )(query_addr)
        get_display = ctypes.CFUNCTYPE(ctypes.c_void_p, ctypes.c_uint, ctypes.c_void_p, ctypes.c_void_p)(
            display_addr
        )
        devices = (ctypes.c_void_p * 4)()
        n_devices = ctypes.c_int(0)
        if not query_devices(4, devices, ctypes.byref(n_devices)) or n_devices.value < 1:
            return False
        display = get_display(_EGL_PLATFORM_DEVICE_EXT, devices[0], None)
        if not display:
            return False
        egl.eglInitialize.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p]
        egl.eglTerminate.argtypes = [ctypes.c_void_p]
        ok = bool(egl.eglInitialize(display, None, None))
        if ok:
            egl.eglTerminate(display)
        return ok
    except (OSError, AttributeError):
        return False


def select_gl_backend() -> str | None:
    """Set ``MUJOCO_GL`` (egl, else osmesa) unless the user set it; returns the value in effect."""
    if "MUJOCO_GL" in os.environ or "mujoco" in sys.modules:
        # Respect the user's choice; once mujoco is imported its backend is fixed anyway.
        return os.environ.get("MUJOCO_GL")
    if _egl_works():
        os.environ["MUJOCO_GL"] = "egl"
    elif ctypes.util.find_library("OSMesa"):
        os.environ["MUJOCO_GL"] = "osmesa"
        os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")
    return os.environ.get("MUJOCO_GL")


MUJOCO_GL = select_gl_backend()
