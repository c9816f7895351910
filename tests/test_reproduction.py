"""Regression tests of the paper reproduction (section IV-C), in seconds.

Numbers asserted here are what this project observes with assets/paper_layout.json and the
settings of scenarios/cases/free_paper_stable.toml / free_paper_unstable.toml (λ = 5 s⁻¹,
Δt = 0.04 s), run through the one runner; the Monte-Carlo through controllers.batch.servo_batch
with the same scenarios' settings. They are the numbers of docs/reproduction.md's claims table.
"""

from __future__ import annotations

import numpy as np
import pytest

from controllers.batch import servo_batch
from controllers.outcome import Outcome, dominant_rates
from controllers.paper import load_paper_layout
from controllers.stability import predict
from scenarios.core.runner import RunOptions, run
from scenarios.paper import common as pc


@pytest.fixture(scope="module")
def layout():
    return load_paper_layout()


@pytest.fixture(scope="module")
def unstable_clean():
    return run(pc.free_paper("unstable"), RunOptions())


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
    res = run(pc.free_paper("stable"), RunOptions())
    assert v.stable and res.prediction.stable and res.result.prediction_agrees
    # the README's: first within tolerance at 24, decided at its horizon (24 + N + dwell, N of
    # the predicted dominant mode), decaying at the predicted sampled rate
    st, rule = res.result.state, res.result.setup.rule
    assert res.outcome is Outcome.CONVERGED and res.outcome_iteration == 134
    assert st.reached_iteration == 24 and st.horizon == 24 + rule.decide_steps + 10
    r_s = dominant_rates(res.prediction.eigenvalues, 5.0, 0.04)[1]
    assert st.observed_rate == pytest.approx(r_s, rel=0.01)
    assert res.trace.feature_error_px[-1] == pytest.approx(5.95e-8, rel=1e-2)
    assert np.linalg.norm(res.trace.translation_error[-1]) < 1e-4


def test_unstable_case_diverges_and_agrees(layout, unstable_clean):
    v = predict(layout.s_star, layout.unstable.z, layout.unstable.z_hat)
    res = unstable_clean
    assert not v.stable and not res.prediction.stable and res.result.prediction_agrees
    # observed: first converges towards s* (min ≈ 0.006 px), then unbounded divergence
    fe = res.trace.feature_error_px
    assert res.outcome is Outcome.DIVERGED
    assert res.outcome_iteration == 1355  # the README's
    assert fe.min() == pytest.approx(0.00637, abs=5e-6) and int(np.argmin(fe)) == 47
    assert fe[-1] > 1000 * fe.min()
    assert np.argmin(fe) < 200  # looks stable at first
    assert 1e3 * np.linalg.norm(res.trace.translation_error[-1]) == pytest.approx(512, abs=0.5)


def test_noise_accelerates_divergence_in_distribution(unstable_clean):
    # single seeds vary (some noisy runs outlive the noise-free one); the claim is tested over
    # 32 seeds: most noisy runs diverge before the noise-free one does, and the stable case
    # with the same noise never diverges.
    sigma = pc.fig4_noise_px()
    assert sigma == 1.0
    steps = unstable_clean.outcome_iteration + 1
    res = {}
    for case in pc.CASES:
        scn = pc.free_paper(case)
        X, z_hat_star, T0 = pc.batch_problem(scn)
        res[case] = servo_batch(
            X,
            np.tile(z_hat_star, (32, 1)),
            T0,
            **pc.batch_settings(scn, steps),
            noise_px=sigma,
            seeds=1000 + np.arange(32),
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


def test_readme_free_camera_rows_and_settings_are_fresh():
    # the rows of Figs. 3–4 and of the intrinsics claim (≈ 10 s: the runs, 2 × 64 noisy
    # servos in a batch, the 80 K̂ variants), regenerated and required verbatim in the block,
    # and the settings sentence as read from the case files
    from scenarios.core import readme_blocks
    from scenarios.paper import fig3_4_free_camera, intrinsics_claim
    from scenarios.paper import reproduce as reproduce_paper

    block = readme_blocks.read_block(reproduce_paper.BLOCK)
    f34 = fig3_4_free_camera.run_all()
    rows = reproduce_paper.free_camera_rows(f34, intrinsics_claim.run_all())
    stale = [r for r in rows if r not in block.splitlines()]
    assert not stale, "README reproduction block is stale:\n" + "\n".join(stale)
    text = reproduce_paper.settings_text(f34["settings"])
    assert (
        text
        == "Settings: λ = 5 s⁻¹, Δt = 0.04 s, t0 = (−1, −1, −1) mm, θu0 = (0.48°, 0.96°, 1.44°)."
    )
    assert text in block
