"""The paper's 6-point experiment (section IV-C) as data: one desired layout s*, two depth sets.

The layout itself is not in the paper (its figures were lost); it is found by the seeded
search ``scenarios/find_paper_layout.py`` and stored in ``assets/paper_layout.json``.
:func:`load_paper_layout` reads it into a frozen :class:`PaperLayout`.

Symbols: s* (6×2) normalized desired image points (optical frame: x right, y down);
z* the true desired depths, ẑ* the uniform estimate, for the *stable* case
(z* = 0.91, 0.83, 0.87, 0.86, 0.91, 0.89 m, ẑ* = 0.88 m) and the *unstable* case
(z = 0.94, 0.85, 0.94, 0.85, 0.95, 0.94 m, ẑ = 0.91 m). The 3-D points of each case, in the
desired camera frame, are X_i = Z_i (x_i, y_i, 1) (eq. 1 with R0 = I, t0 = 0).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from controllers.arrays import readonly
from controllers.assets import asset_path
from controllers.camera import Intrinsics
from controllers.errors import ConfigurationError, InvalidInputError, ShapeMismatchError
from controllers.interaction import as_depths, as_integer, as_points, as_real_number

#: File name of the layout in the assets folder (:mod:`controllers.assets`).
LAYOUT_NAME = "paper_layout.json"


def default_layout_path() -> Path:
    """Where the committed layout file is (checkout ``assets/`` or installed package data)."""
    return asset_path(LAYOUT_NAME)


@dataclass(frozen=True, eq=False)
class DepthCase:
    """One depth set of section IV-C: true desired depths z* (n,), assumed ẑ* (n,)."""

    name: str
    z: np.ndarray
    z_hat: np.ndarray

    def points_camera(self, s_star: np.ndarray) -> np.ndarray:
        """X_i = Z_i (x_i, y_i, 1) (n, 3): the 3-D points in the desired camera frame (eq. 1)."""
        s = as_points(s_star, "s_star")
        if s.shape != (len(self.z), 2):
            raise ShapeMismatchError(f"s_star must be ({len(self.z)}, 2), got {s.shape}")
        return self.z[:, None] * np.concatenate([s, np.ones((s.shape[0], 1))], axis=1)


@dataclass(frozen=True, eq=False)
class PaperLayout:
    """The 6-point layout of section IV-C and its two depth cases.

    s_star: (6, 2) normalized desired points; stable / unstable: :class:`DepthCase`;
    image: (width, height, fovy_deg) of the camera the layout was sized for;
    search: the search parameters (seed, bounds, …) as stored; results: the eigenvalues and
    margins recorded by the search (for reference; recompute them with controllers.stability).
    """

    s_star: np.ndarray
    stable: DepthCase
    unstable: DepthCase
    image: tuple[int, int, float]
    search: dict
    results: dict

    @property
    def intrinsics(self) -> Intrinsics:
        """K of the camera the layout was sized for (MuJoCo convention, controllers.camera)."""
        w, h, fovy = self.image
        return Intrinsics.from_fovy(fovy, int(w), int(h))

    def case(self, name: str) -> DepthCase:
        if name == "stable":
            return self.stable
        if name == "unstable":
            return self.unstable
        raise ConfigurationError(f"unknown depth case {name!r}; choose 'stable' or 'unstable'")


def layout_from_dict(data: dict) -> PaperLayout:
    """Build a :class:`PaperLayout` from the JSON structure written by find_paper_layout.py."""
    try:
        s = as_points(data["s_star"], "s_star")
        cases = {}
        for name in ("stable", "unstable"):
            c = data["cases"][name]
            z = as_depths(c["z"], s.shape[0], f"{name}.z")
            zh = as_depths(c["z_hat"], s.shape[0], f"{name}.z_hat")
            cases[name] = DepthCase(name, readonly(z), readonly(zh))
        img = data["image"]
        image = (
            as_integer(img["width"], "image width", 1),
            as_integer(img["height"], "image height", 1),
            as_real_number(img["fovy_deg"], "image fovy_deg"),
        )
    except KeyError as exc:
        raise InvalidInputError(f"paper layout data lacks the key {exc}") from None
    except (TypeError, IndexError) as exc:  # a list or a number where a table is expected
        raise InvalidInputError(f"paper layout data is malformed: {exc}") from None
    return PaperLayout(
        s_star=readonly(s),
        stable=cases["stable"],
        unstable=cases["unstable"],
        image=image,
        search=dict(data.get("search", {})),
        results=dict(data.get("results", {})),
    )


def load_paper_layout(path: str | Path | None = None) -> PaperLayout:
    """Read ``assets/paper_layout.json`` (or ``path``) into a :class:`PaperLayout`."""
    p = default_layout_path() if path is None else Path(path)
    if not p.is_file():
        raise ConfigurationError(
            f"paper layout file {p} not found; regenerate it with scenarios/find_paper_layout.py"
        )
    return layout_from_dict(json.loads(p.read_text()))
