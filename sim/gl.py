"""The one place ``sim`` imports MuJoCo: a broken GL platform never breaks the import.

``import mujoco`` initialises the GL backend named by MUJOCO_GL (``sim/__init__`` defaults it
to ``egl``). A name MuJoCo does not know (a typo) or a platform that fails to load (e.g.
``osmesa`` without its library) would make that import raise, and take down runs that need no
rendering at all (the exact projection, ``--ideal-features``). So MuJoCo is imported here with
rendering switched off when the requested platform is unusable; the physics works as ever, and
:func:`require_rendering` (called where a renderer is made) raises
:class:`~controllers.errors.RenderingUnavailableError` naming the problem: a typo is named as a
typo (with the closest valid name), a missing platform says what to install, and a MuJoCo that
was imported before ``sim`` is told as such (its backend was chosen then, not here).
"""

from __future__ import annotations

import difflib
import os
import sys

from controllers.errors import RenderingUnavailableError

#: the platforms MuJoCo's Python bindings accept on Linux (``gl_context``)
GL_PLATFORMS = ("egl", "osmesa", "glfw", "glx")
_DISABLED = ("disable", "disabled", "off", "false", "0")
_ENABLED = ("enable", "enabled", "on", "true", "1", "")

GL_HELP = (
    "MuJoCo could not initialise the headless OpenGL platform MUJOCO_GL={gl!r}: {err}. "
    "Install an EGL/OpenGL runtime, e.g. on Debian/Ubuntu `apt-get install libegl1 libgl1 "
    "libegl-mesa0` (Mesa's software llvmpipe works without a GPU) and keep MUJOCO_GL=egl "
    "(the default set by `sim`); without rendering, use World.step(render=False) and "
    "World.project_target() (or --ideal-features)."
)


def gl_typo(value: str | None) -> str | None:
    """The message for a MUJOCO_GL value MuJoCo does not know (None if it is a valid one)."""
    v = (value or "").strip().lower()
    if v in GL_PLATFORMS or v in _DISABLED or v in _ENABLED:
        return None
    close = difflib.get_close_matches(v, GL_PLATFORMS, n=1, cutoff=0.5)
    hint = f"did you mean {close[0]!r}? " if close else ""
    return (
        f"MUJOCO_GL={value!r} is not a MuJoCo GL platform (a typo?): {hint}expected one of "
        f"{', '.join(GL_PLATFORMS)}; use MUJOCO_GL=egl for headless rendering"
    )


def _import_mujoco():
    """(mujoco, problem): MuJoCo imported, with rendering off if the platform is unusable."""
    before = "mujoco" in sys.modules
    requested = os.environ.get("MUJOCO_GL")
    typo = None if before else gl_typo(requested)
    if typo is None:
        try:
            import mujoco

            if before:
                return mujoco, _chosen_before(mujoco)
            return mujoco, None
        except (ImportError, AttributeError, RuntimeError, OSError) as exc:
            problem = GL_HELP.format(gl=requested, err=f"{type(exc).__name__}: {exc}")
    else:
        problem = typo
    for name in [m for m in sys.modules if m == "mujoco" or m.startswith("mujoco.")]:
        del sys.modules[name]  # a half-initialised import: start again without GL
    os.environ["MUJOCO_GL"] = "disable"
    try:
        import mujoco
    finally:
        if requested is None:
            del os.environ["MUJOCO_GL"]
        else:
            os.environ["MUJOCO_GL"] = requested
    return mujoco, problem


def _chosen_before(mujoco) -> str | None:
    """mujoco was imported before sim: the backend it chose then (None if it is usable here)."""
    ctx = sys.modules.get("mujoco.rendering.classic.gl_context")
    chosen = getattr(ctx, "_MUJOCO_GL", None)
    if chosen in ("egl", "osmesa"):
        return None
    shown = "unset (GLFW, which needs a display)" if not chosen else repr(chosen)
    return (
        f"mujoco was imported before sim, with MUJOCO_GL {shown}: its GL backend was chosen "
        "then. Import sim first, or set MUJOCO_GL=egl in the environment"
    )


mujoco, GL_PROBLEM = _import_mujoco()


def require_rendering() -> None:
    """Raise RenderingUnavailableError if MuJoCo was imported without a usable GL platform."""
    if GL_PROBLEM is not None:
        raise RenderingUnavailableError(GL_PROBLEM)


__all__ = ["GL_HELP", "GL_PLATFORMS", "GL_PROBLEM", "gl_typo", "mujoco", "require_rendering"]
