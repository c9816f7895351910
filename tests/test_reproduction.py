"""Regression tests of the paper reproduction (section IV-C), in seconds.

Numbers asserted here are what this project observes with assets/paper_layout.json and the
settings of scenarios/paper_common.py (λ = 5 s⁻¹, Δt = 0.04 s).
"""

from __future__ import annotations

import numpy as np
import pytest

from controllers.outcome import Outcome
from controllers.paper import load_paper_layout
from controllers.stability import predict
from scenarios.paper import common as pc
from scenarios.paper.free_camera import simulate, simulate_batch


@pytest.fixture(scope="module")
def layout():
    return load_paper_layout()


def test_layout_meets_the_search_constraints(layout):
    s = layout.s_star
    assert np.all(np.abs(s[:, 0]) <= 0.33) and np.all(np.abs(s[:, 1]) <= 0.25)
    d = np.linalg.norm(s[:, None] - s[None], axis=-1) + np.eye(6)
    assert d.min() >= 0.04
    vs = predict(s, layout.stable.z, layout.stable.z_hat)
    assert vs.stable and vs.sufficient.holds and vs.sufficient.j == 2
    vu = predict(s, layout.unstable.z, layout.unstable.z_hat)
    assert vu.n_unstable == 1 and not vu.sufficient.holds


def test_stable_case_converges_and_agrees(layout):
    v = predict(layout.s_star, layout.stable.z, layout.stable.z_hat)
    run = simulate(pc.scene(layout, "stable"), pc.initial_camera_pose(), pc.config())
    assert v.stable
    assert run.outcome is Outcome.CONVERGED
    assert run.feature_error_px[-1] < 0.5
    assert np.linalg.norm(run.translation[-1]) < 1e-4


def test_unstable_case_diverges_and_agrees(layout):
    v = predict(layout.s_star, layout.unstable.z, layout.unstable.z_hat)
    run = simulate(pc.scene(layout, "unstable"), pc.initial_camera_pose(), pc.config())
    assert not v.stable
    # observed: first converges towards s* (min ≈ 0.006 px), then unbounded divergence
    fe = run.feature_error_px
    assert run.outcome is Outcome.DIVERGED
    assert fe.min() < 0.05
    assert fe[-1] > 1000 * fe.min()
    assert 500 < run.outcome_iteration < pc.MAX_ITERATIONS
    assert np.argmin(fe) < 200  # looks stable at first


def test_noise_accelerates_divergence_in_distribution(layout):
    # single seeds vary (some noisy runs outlive the noise-free one); the claim is tested over
    # 32 seeds: the median divergence iteration is earlier than the noise-free one, and the
    # stable case with the same noise never diverges.
    clean = simulate(pc.scene(layout, "unstable"), pc.initial_camera_pose(), pc.config())
    res = {}
    for case in ("unstable", "stable"):
        sc = pc.scene(layout, case)
        res[case] = simulate_batch(
            sc.points,
            np.tile(sc.z_hat_star, (32, 1)),
            pc.initial_camera_pose(),
            sc.intrinsics,
            sc.width,
            sc.height,
            pc.config(pc.NOISE_PX, seed=1000, max_iterations=clean.outcome_iteration + 1),
            check_every=100,
        )
    div = np.array([o is Outcome.DIVERGED for o in res["unstable"].outcomes])
    assert div.mean() > 0.5  # most noisy runs diverge before the noise-free one does
    assert not any(o is Outcome.DIVERGED for o in res["stable"].outcomes)


def test_readme_reproduction_block_is_fresh():
    # the full regeneration takes tens of seconds (free-camera runs, searches, timings):
    # regenerate the cheap deterministic rows and require each, verbatim, in the README block
    from scenarios.core import readme_blocks
    from scenarios.paper import reproduce as reproduce_paper

    block = readme_blocks.read_block(reproduce_paper.BLOCK)
    assert block is not None, "README has no reproduction block: run scenarios/reproduce_paper.py"
    stale = [r for r in reproduce_paper.cheap_rows() if r not in block.splitlines()]
    assert not stale, (
        "README reproduction block is stale, rerun scenarios/reproduce_paper.py:\n"
        + ("\n".join(stale))
    )
    assert "| claim | paper | this project | holds? | command |" in block
