"""The report's new parts on small synthetic tables: the confusion table with the outcome
``not_left_yet``, the observed against the predicted rate (the share within 5 % among the runs
whose mode is resolvable, the runs outside with their replay commands, the PNG), the skip of a
data set without rates, and the most surprising runs."""

from __future__ import annotations

import numpy as np
import pytest

from scenarios.core import palette
from scenarios.study.figures import figure_rates
from scenarios.study.stats import Data, disagreements, largest_retreats, rate_agreement, rate_skip
from scenarios.study.tables import md_confusion, md_rates, md_surprises, rate_line, summary_md

FOLDER = "out/studies/x"


def data(rows: list[dict], rates: bool = True) -> Data:
    """A data set of ``rows`` (each: the columns the report reads; defaults below)."""
    base = {"interaction": "mean", "depth_error": 0.1, "depth_model": "uniform", "roll_deg": 0.0,
            "rotation_deg": 0.0, "translation_mm": 0.0, "distance_ratio": 1.0,
            "pred_stable": True, "pred_max_real": -0.5, "outcome": "converged",
            "outcome_iteration": 50, "max_retreat_mm": 1.0, "pred_rate_sampled": -2.0,
            "obs_rate": -2.0, "decide_steps": 100, "cap": 600}  # fmt: skip
    full = [{**base, **r, "run": i, "chunk": 0} for i, r in enumerate(rows)]
    cols = {k: np.array([r[k] for r in full]) for k in full[0]}
    cols["pred_stable"] = np.array([r["pred_stable"] for r in full], dtype=object)
    for k in ("obs_rate", "pred_rate_sampled", "max_retreat_mm", "pred_max_real"):
        cols[k] = np.array([np.nan if r[k] is None else r[k] for r in full], dtype=float)
    if not rates:
        for k in ("obs_rate", "pred_rate_sampled", "decide_steps", "cap"):
            del cols[k]
    return Data("x", "synthetic", cols, (1, 1), FOLDER)


def replay(n: int) -> str:
    return f"`uv run scenarios/run.py --from-study {FOLDER} --run {n}`"


# --- (b) the confusion table -------------------------------------------------------------------
def test_confusion_counts_not_left_yet_as_its_own_column():
    rows = (
        [{"outcome": "converged"}] * 3
        + [{"outcome": "not_left_yet"}] * 2
        + [{"outcome": "iteration_cap"}]
        + [{"pred_stable": False, "pred_max_real": 0.2, "outcome": o}
           for o in ("not_left_yet", "not_left_yet", "diverged", "converged", "singular")]
        + [{"roll_deg": 90.0, "outcome": "diverged"}]  # not near the goal: not counted
    )  # fmt: skip
    text = md_confusion(data(rows))
    lines = text.splitlines()
    assert lines[0].startswith("| L̂ | predicted | runs | converged | not left yet | iteration cap")
    # converged, not left yet, iteration cap, local minimum, diverged, features lost, other
    want = "| mean | stable | 6 | 3 | 2 | 1 | 0 | 0 | 0 | 0 | 3 (50.0 % [18.8, 81.2]) | — |"
    assert lines[2] == want
    assert lines[3].startswith("| mean | unstable | 5 | 1 | 2 | 0 | 0 | 1 | 0 | 1 | — | 1 (20.0 %")
    assert len(lines) == 4


# --- (c) the observed against the predicted rate -----------------------------------------------
RATES = (
    [{"pred_rate_sampled": -2.0, "obs_rate": -2.0 * f} for f in (1.0, 1.02, 0.97, 1.049)]
    + [{"pred_rate_sampled": 0.5, "obs_rate": 0.51, "pred_stable": False, "pred_max_real": 0.1,
        "outcome": "not_left_yet"}]
    + [{"pred_rate_sampled": -1.0, "obs_rate": -1.2}]  # 20 % off
    + [{"pred_rate_sampled": -1.0, "obs_rate": -0.9}]  # 10 % off
    + [{"pred_rate_sampled": -1.5, "obs_rate": None}]  # resolvable, no rate: off
    + [{"pred_rate_sampled": -0.01, "obs_rate": -0.5, "decide_steps": 5000}]  # beyond the cap
    + [{"pred_rate_sampled": 0.0, "obs_rate": None, "decide_steps": -1}]  # no mode
    + [{"roll_deg": 45.0, "pred_rate_sampled": -1.0, "obs_rate": -3.0}]  # not near the goal
)  # fmt: skip


def test_rate_agreement_among_the_resolvable_runs():
    d = data(RATES)
    a = rate_agreement(d)
    assert a["near"].sum() == 10 and a["resolvable"].sum() == 8
    assert (a["resolvable"] & a["within"]).sum() == 5
    assert a["off"].tolist() == [7, 5, 6]  # no rate (∞), then 20 %, then 10 %
    line = rate_line(d)
    assert "5 of 8 near-goal runs whose mode is resolvable" in line
    assert "1 of them without a measurable rate" in line and "(10 near-goal runs in all)" in line
    text = md_rates(d)
    for n in (5, 6, 7):
        assert replay(n) in text
    assert replay(8) not in text and replay(10) not in text


def test_the_rate_plot(tmp_path):
    palette.style()
    path = figure_rates(data(RATES), tmp_path / "rates.png")
    assert path == tmp_path / "rates.png" and path.stat().st_size > 10_000


@pytest.mark.parametrize("rates", [False, True])
def test_a_data_set_without_rates_skips_the_plot_saying_why(tmp_path, rates):
    rows = [{"pred_rate_sampled": None, "obs_rate": None}] * 3
    d = data(rows, rates=rates)
    why = rate_skip(d)
    assert why is not None and ("pred_rate_sampled" in why or "obs_rate" in why)
    assert figure_rates(d, tmp_path / "rates.png") is None and not (tmp_path / "rates.png").exists()
    assert rate_line(d) == f"Rate comparison skipped: {why}."
    assert "Rate comparison skipped" in summary_md(d, [])


# --- (a) the most surprising runs --------------------------------------------------------------
def test_surprising_runs_come_with_their_replay_commands():
    rows = [
        {"outcome": "diverged", "pred_max_real": -0.01},  # 0: stable predicted, weakly
        {"outcome": "not_left_yet", "pred_max_real": -0.8},  # 1: stable predicted, strongly
        {"outcome": "converged", "pred_stable": False, "pred_max_real": 0.3},  # 2
        {"outcome": "iteration_cap"},  # 3: says nothing of stability
        {"outcome": "converged"},  # 4: agrees
        {"outcome": "diverged", "roll_deg": 120.0, "max_retreat_mm": 900.0},  # 5: far start
        {"outcome": "diverged", "pred_stable": None, "max_retreat_mm": 40.0},  # 6: no prediction
    ]
    d = data(rows)
    assert disagreements(d).tolist() == [1, 2, 0]
    assert largest_retreats(d, 2).tolist() == [5, 6]
    text = md_surprises(d, k=3)  # retreats: 5, 6, then 0 (the first of the ties)
    assert "contradicts the local prediction at s*: 3" in text
    for n in (0, 1, 2, 5, 6):
        assert replay(n) in text
    assert replay(3) not in text and replay(4) not in text
    assert text.index(replay(1)) < text.index(replay(2)) < text.index(replay(0))
