"""Golden-image tests of the renderer (dm_control style): the wrist view of each target at its
reference pose, compared with committed images with a tolerance.

Regenerate the goldens (after an intended change of the scene) with
``uv run python tests/test_golden_images.py`` and look at them before committing.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from sim.ik import solve_camera_ik
from sim.scene import Q_VIEW
from sim.targets import default_posts_target, planar_dot_target
from sim.world import World, WorldConfig

GOLDEN = Path(__file__).resolve().parent / "golden"
SIZE = (160, 120)  # compared at quarter resolution, grey
MEAN_TOL = 2.0  # mean |difference| (grey levels)
OUTLIER_LEVEL, OUTLIER_FRACTION = 40, 0.005  # at most 0.5 % of pixels off by > 40 levels

TARGETS = {"planar": planar_dot_target, "posts": default_posts_target}


def render(name: str) -> np.ndarray:
    target = TARGETS[name]()
    with World(WorldConfig(target=target)) as world:
        if target.T_target_cam_reference is not None:
            T_des = world.T_world_target @ target.T_target_cam_reference
        else:
            T_des = world.T_world_cam_facing_target(0.9)
        res = solve_camera_ik(world.model, T_des, Q_VIEW, q_rest=Q_VIEW)
        assert res.converged
        image = world.reset(res.q, render=True).image
    grey = cv2.cvtColor(np.ascontiguousarray(image), cv2.COLOR_RGB2GRAY)
    return cv2.resize(grey, SIZE, interpolation=cv2.INTER_AREA)


@pytest.mark.render
@pytest.mark.parametrize("name", sorted(TARGETS))
def test_wrist_view_matches_golden(name):
    golden = cv2.imread(str(GOLDEN / f"wrist_{name}.png"), cv2.IMREAD_GRAYSCALE)
    assert golden is not None, f"missing golden image for {name}"
    diff = np.abs(render(name).astype(int) - golden.astype(int))
    assert diff.mean() < MEAN_TOL, diff.mean()
    assert np.mean(diff > OUTLIER_LEVEL) < OUTLIER_FRACTION, np.mean(diff > OUTLIER_LEVEL)


def test_golden_comparison_can_fail():
    """A moved target must fail the comparison (the tolerance is not vacuous)."""
    golden = cv2.imread(str(GOLDEN / "wrist_planar.png"), cv2.IMREAD_GRAYSCALE)
    shifted = np.roll(golden, 3, axis=1)
    diff = np.abs(shifted.astype(int) - golden.astype(int))
    assert diff.mean() >= MEAN_TOL or np.mean(diff > OUTLIER_LEVEL) >= OUTLIER_FRACTION


if __name__ == "__main__":
    GOLDEN.mkdir(exist_ok=True)
    for n in TARGETS:
        cv2.imwrite(str(GOLDEN / f"wrist_{n}.png"), render(n))
        print("wrote", GOLDEN / f"wrist_{n}.png")
