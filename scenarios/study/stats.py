"""A study's data set as numbers: the columns, rates with Wilson intervals, the tables behind
the report (P(converged) per cell, the local prediction against the outcome, the surprising
runs, the observed rate against the predicted one)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from scenarios.study.dataset import read_dataset, read_manifest


def wilson(k, n, z: float = 1.959964) -> tuple[np.ndarray, np.ndarray]:
    """Wilson score interval (95 % for the default z) of a proportion k/n; (lo, hi), NaN if
    n = 0 (works on arrays)."""
    k, n = np.asarray(k, dtype=float), np.asarray(n, dtype=float)
    with np.errstate(invalid="ignore", divide="ignore"):
        p = k / n
        den = 1.0 + z * z / n
        centre = (p + z * z / (2 * n)) / den
        half = z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return centre - half, centre + half


@dataclass(frozen=True, eq=False)
class Data:
    """A data set as numpy columns, with its manifest."""

    name: str
    description: str
    cols: dict
    #: (parts found, chunks of the study): a study stopped before the end is reported as such
    parts: tuple[int, int] = (0, 0)
    #: the data set's folder (what the replay commands name)
    folder: str = "DIR"

    @property
    def label(self) -> str:
        done, total = self.parts
        return self.name + ("" if done == total else f" (partial: {done} of {total} chunks)")

    @property
    def n(self) -> int:
        return len(self.cols["run"])

    def varies(self, name: str) -> bool:
        return len(np.unique(self.cols[name])) > 1

    def levels(self, name: str) -> list:
        """The sorted distinct values of column ``name``."""
        return sorted(np.unique(self.cols[name]).tolist())


def load(folder: Path) -> Data:
    """The data set of a study folder (its parts and _study.json, each verified:
    :func:`scenarios.study.dataset.read_dataset`) as :class:`Data`."""
    folder = Path(folder)
    m = read_manifest(folder)
    table = read_dataset(folder, m)
    cols = {c: table.column(c).to_numpy(zero_copy_only=False) for c in table.column_names}
    for c in ("pred_routh_hurwitz", "pred_stable"):
        cols[c] = np.array([None if v is None else bool(v) for v in table.column(c).to_pylist()])
    parts = (len(np.unique(cols["chunk"])), int(m["chunks"]))
    return Data(m["name"], m["description"], cols, parts, str(folder))


def rate(d: Data, mask: np.ndarray, outcome: str = "converged"):
    """(k, n, p, lo, hi) of ``outcome`` among the runs of ``mask``."""
    n = int(mask.sum())
    k = int((d.cols["outcome"][mask] == outcome).sum())
    lo, hi = wilson(k, n)
    return k, n, (k / n if n else math.nan), float(lo), float(hi)


def convergence_table(d: Data) -> list[dict]:
    """P(converged) per (L̂, depth error) among the runs at the neutral start (if any vary,
    over all of them otherwise)."""
    base = near_goal(d)
    base = base if base.any() else np.ones(d.n, bool)
    rows = []
    for choice in d.levels("interaction"):
        for rho in d.levels("depth_error"):
            m = base & (d.cols["interaction"] == choice) & (d.cols["depth_error"] == rho)
            k, n, p, lo, hi = rate(d, m)
            rows.append(dict(choice=choice, rho=float(rho), k=k, n=n, p=p, lo=lo, hi=hi))
    return rows


#: the largest start offsets from the base's own pose that still count as near the goal
NEAR_GOAL_MM, NEAR_GOAL_DEG = 1.0, 1.0


def near_goal(d: Data) -> np.ndarray:
    """The runs (bool mask) that start near the base's own pose: no roll, the base's distance,
    and at most :data:`NEAR_GOAL_MM` / :data:`NEAR_GOAL_DEG` of translation / rotation in a
    random direction (the base's own start is one of them)."""
    c = d.cols
    return (
        (c["roll_deg"] == 0.0)
        & (c["distance_ratio"] == 1.0)
        & (np.abs(c["translation_mm"].astype(float)) <= NEAR_GOAL_MM)
        & (np.abs(c["rotation_deg"].astype(float)) <= NEAR_GOAL_DEG)
    )


def confusion(d: Data, choice: str | None = None) -> dict:
    """Near-goal runs with a prediction: counts of (predicted stable?, outcome)."""
    m = near_goal(d) & np.array([v is not None for v in d.cols["pred_stable"]])
    if choice is not None:
        m &= d.cols["interaction"] == choice
    out: dict = {}
    for pred, o in zip(d.cols["pred_stable"][m], d.cols["outcome"][m]):
        key = ("stable" if pred else "unstable", o)
        out[key] = out.get(key, 0) + 1
    return out


#: what an outcome says of local stability (None: nothing): NOT_LEFT_YET is within tolerance at
#: the horizon with a growing mode, an unstable mode that has not left yet
OBSERVED_STABLE = {"converged": True, "diverged": False, "local_minimum": False,
                   "features_lost": False, "not_left_yet": False}  # fmt: skip


def disagreements(d: Data) -> np.ndarray:
    """The near-goal runs (indices) whose outcome says the opposite of the local prediction
    (:data:`OBSERVED_STABLE`), the most confident prediction (largest |max Re eig Q|) first."""
    pred = d.cols["pred_stable"]
    seen = np.array([OBSERVED_STABLE.get(o) for o in d.cols["outcome"]], dtype=object)
    m = near_goal(d) & np.array([p is not None and s is not None and p != s
                                 for p, s in zip(pred, seen)], dtype=bool)  # fmt: skip
    idx = np.flatnonzero(m)
    conf = np.abs(d.cols["pred_max_real"][idx].astype(float))
    return idx[np.argsort(-conf, kind="stable")]


def largest_retreats(d: Data, k: int = 10) -> np.ndarray:
    """The ``k`` runs (indices) of the largest retreat along the optical axis, largest first."""
    r = d.cols["max_retreat_mm"].astype(float)
    idx = np.flatnonzero(np.isfinite(r))
    return idx[np.argsort(-r[idx], kind="stable")][:k]


#: the columns of the rate comparison (verdict v2)
RATE_COLUMNS = ("obs_rate", "pred_rate_sampled", "decide_steps", "cap")
#: the relative band of the rate comparison
RATE_BAND = 0.05


def rate_skip(d: Data) -> str | None:
    """Why the rate comparison cannot be made of this data set (None: it can)."""
    missing = [c for c in RATE_COLUMNS if c not in d.cols]
    if missing:
        return (f"no {', '.join(missing)} column{'s' if len(missing) > 1 else ''}: a data set "
                "written before the observed and predicted rates were recorded")  # fmt: skip
    m = near_goal(d)
    if not m.any():
        return "no near-goal run (the rate comparison is made at the base's own start)"
    if not np.isfinite(d.cols["pred_rate_sampled"][m].astype(float)).any():
        return "no near-goal run has a predicted rate (pred_rate_sampled is null)"
    return None


#: A resolvable run's dominant mode is *excited* when, linearised from its start, it carries at
#: least this share of ‖p − p*‖ where the rate's window begins
#: (:func:`controllers.stability.dominant_share`): otherwise the window sees the next mode too.
DOMINANT_SHARE = 0.9


def rate_agreement(d: Data) -> dict:
    """Observed against predicted (sampled) rate for the near-goal runs: the masks ``near``,
    ``resolvable`` (its mode decides within the budget: 0 < decide_steps ≤ cap and its horizon
    within the cap), ``excited``
    (resolvable, and the start excites the dominant mode: :data:`DOMINANT_SHARE`), ``within``
    (|obs − pred| ≤ :data:`RATE_BAND` |pred|) and ``off`` (resolvable, not within: indices, the
    largest relative difference first; no observed rate counts as infinite)."""
    near = near_goal(d)
    obs = d.cols["obs_rate"].astype(float)
    pred = d.cols["pred_rate_sampled"].astype(float)
    n_dec = d.cols["decide_steps"].astype(float)
    cap = d.cols["cap"].astype(float)
    resolvable = near & (n_dec > 0) & (n_dec <= cap)
    if "horizon" in d.cols:
        resolvable &= d.cols["horizon"].astype(float) <= cap
    share = (
        d.cols["dominant_share"].astype(float)
        if "dominant_share" in d.cols
        else np.full(d.n, np.nan)
    )
    with np.errstate(invalid="ignore"):
        excited = resolvable & (share >= DOMINANT_SHARE)
    with np.errstate(invalid="ignore", divide="ignore"):
        rel = np.abs(obs - pred) / np.abs(pred)
    rel = np.where(np.isfinite(rel), rel, np.inf)
    within = near & (rel <= RATE_BAND)
    off = np.flatnonzero(resolvable & ~within)
    return {"near": near, "resolvable": resolvable, "excited": excited, "within": within,
            "relative": rel,
            "off": off[np.argsort(-rel[off], kind="stable")]}  # fmt: skip
