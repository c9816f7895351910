"""The one place ``sim`` imports MuJoCo: a broken GL platform becomes a clear error.

``import mujoco`` already initialises the GL backend named by MUJOCO_GL (``sim/__init__``
defaults it to ``egl``); if that platform is missing, MuJoCo fails with an obscure
ImportError/AttributeError. Re-raise it as RenderingUnavailableError saying what to install.
"""

from __future__ import annotations

import os

from controllers.errors import RenderingUnavailableError

GL_HELP = (
    "MuJoCo could not initialise the headless OpenGL platform MUJOCO_GL={gl!r}: {err}. "
    "Install an EGL/OpenGL runtime, e.g. on Debian/Ubuntu `apt-get install libegl1 libgl1 "
    "libegl-mesa0` (Mesa's software llvmpipe works without a GPU) and keep MUJOCO_GL=egl "
    "(the default set by `sim`); without rendering, use World.step(render=False) and "
    "World.project_target()."
)

try:
    import mujoco
except (ImportError, AttributeError, RuntimeError, OSError) as exc:  # pragma: no cover
    raise RenderingUnavailableError(
        GL_HELP.format(gl=os.environ.get("MUJOCO_GL"), err=f"{type(exc).__name__}: {exc}")
    ) from exc

__all__ = ["GL_HELP", "mujoco"]
