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
any ``sim`` module); a user's own setting wins. A bad setting does not break the import
(:mod:`sim.gl`): rendering then raises RenderingUnavailableError naming the problem.
"""

import os
import sys

if "mujoco" not in sys.modules:
    os.environ.setdefault("MUJOCO_GL", "egl")
# else: mujoco was imported before sim and its GL backend is already chosen; setting MUJOCO_GL
# now would only make later messages name a platform that was never tried. sim.gl reads
# the backend MuJoCo actually chose and rendering says so (sim.gl.require_rendering).
