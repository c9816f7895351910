"""The simulated world: a MuJoCo Panda with a wrist camera, targets, rendering and perception.

``sim`` knows nothing of visual servoing. Submodules:

* :mod:`sim.robot_description` – where the Panda URDF comes from (no MuJoCo import);
* :mod:`sim.geometry` – 4×4 homogeneous transforms ``T_a_b`` (pose of frame b in frame a);
* :mod:`sim.targets` – targets as data (feature points in the target frame + how they are drawn);
* :mod:`sim.scene` – the MjSpec scene, the wrist camera and ``T_HAND_CAM``;
* :mod:`sim.world` – :class:`~sim.world.World`: step with joint velocities, observe, render;
* :mod:`sim.perception` – OpenCV dot extraction with ordered, tracked, explicitly lost points;
* :mod:`sim.ik` – a small damped-least-squares IK (for placing things, not for control).

Headless rendering: ``MUJOCO_GL`` defaults to ``egl`` (set here, before MuJoCo is imported by
any ``sim`` module); a user's own setting wins.
"""

import os
import sys

if "mujoco" in sys.modules and "MUJOCO_GL" not in os.environ:  # pragma: no cover
    import warnings

    warnings.warn(
        "mujoco was imported before sim: its GL backend is already chosen (GLFW, which needs a "
        "display). Import sim first, or set MUJOCO_GL=egl in the environment.",
        RuntimeWarning,
        stacklevel=2,
    )
os.environ.setdefault("MUJOCO_GL", "egl")
