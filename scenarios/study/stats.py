"""A study's data set as numbers: the columns, rates with Wilson intervals, the tables behind
the report (P(converged) per cell, the local prediction against the outcome)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from scenarios.study.dataset import read_dataset, read_manifest

#: the start factors at their neutral value: a near-goal run starts at the base's own pose
NEUTRAL_START = {"roll_deg": 0.0, "rotation_deg": 0.0, "translation_mm": 0.0, "distance_ratio": 1.0}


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
    """The data set of a study folder (its parts and study.json, each verified:
    :func:`scenarios.study.dataset.read_dataset`) as :class:`Data`."""
    folder = Path(folder)
    m = read_manifest(folder)
    table = read_dataset(folder, m)
    cols = {c: table.column(c).to_numpy(zero_copy_only=False) for c in table.column_names}
    for c in ("pred_routh_hurwitz", "pred_stable"):
        cols[c] = np.array([None if v is None else bool(v) for v in table.column(c).to_pylist()])
    parts = (len(np.unique(cols["chunk"])), int(m["chunks"]))
    return Data(m["name"], m["description"], cols, parts)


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


def near_goal(d: Data) -> np.ndarray:
    """The runs (bool mask) that start at the base's own pose (:data:`NEUTRAL_START`)."""
    m = np.ones(d.n, bool)
    for key, v in NEUTRAL_START.items():
        m &= d.cols[key] == v
    return m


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
