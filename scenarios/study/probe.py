"""Factor levels that could only fail at run time are refused at load, in one line.

A study file's values are each in their range (:mod:`scenarios.study.spec`), but some fail only
in combination with the base (a random layout of 64 points ≥ 20 px apart does not fit a 640×480
image) or in the numerics (K̂ = 10³⁰⁰ K, ẑ = 10³⁰⁰ z). So, as a scenario file is checked by
building what it describes, :func:`check_levels` builds the runs of the extreme levels before
anything runs, through the code of the chunks:

* the base alone (every factor at its default), then each category level (world, depth model,
  L̂) and each number factor's lowest and highest level (under every world and depth model of
  the study), then all number factors at their lowest and at their highest levels together;
* each probe builds the run's problem (:func:`scenarios.study.problem.problem`) and its local
  prediction at s*, and on the free camera two steps of the batched servo loop (a Panda probe
  builds its scenario, not the MuJoCo run: an unreachable start is an ``error`` row, not a
  failure of the study);
* a random layout size is refused when fewer than :data:`MIN_LAYOUT_SHARE` of the draws give a
  layout (a run makes :data:`scenarios.study.problem.LAYOUT_DRAWS`; with 5 % a run then finds
  none with a probability below 10⁻²²), with the largest size that fits.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from controllers.errors import ConfigurationError, IBVSError
from scenarios.core.runner import estimated_intrinsics
from scenarios.core.scenario_file import show_toml_value
from scenarios.study.spec import FACTOR_NAMES, FACTORS, StudySpec

#: the smallest share of draws that must give a random layout of the largest size
MIN_LAYOUT_SHARE = 0.05
#: draws of the load-time estimate of that share (fixed seed)
LAYOUT_PROBE_DRAWS = 200
#: the failures of the numerics a probe turns into a one-line refusal
_FAILURES = (IBVSError, ValueError, ArithmeticError, np.linalg.LinAlgError)


def check_levels(spec: StudySpec, source: str, defaults: dict) -> None:
    """Refuse (ConfigurationError, one line) the levels of ``spec`` that cannot run
    (module docstring); ``defaults``: every factor's default value."""
    _check_layouts(spec, source)
    neutral = {name: defaults[name] for name in FACTOR_NAMES}
    probes = [("base", neutral, "the base scenario's runs cannot start")]
    for name in ("world", "depth_model", "interaction"):
        for v in _levels(spec, name):
            probes.append((f"factors.{name} = {show_toml_value(v)}", {**neutral, name: v}, ""))
    worlds, models = _levels(spec, "world"), _levels(spec, "depth_model")
    numbers = [n for n in FACTOR_NAMES if FACTORS[n].kind == "number"]
    for name in numbers:
        for v in _extremes(spec, name):
            for w in worlds:
                for m in models:
                    row = {**neutral, "world": w, "depth_model": m, name: v}
                    probes.append((f"factors.{name} = {show_toml_value(v)}", row, ""))
    for pick in (0, -1):
        for w in worlds:
            for m in models:
                row = {**neutral, "world": w, "depth_model": m}
                row.update({n: _extremes(spec, n)[pick] for n in (*numbers, "layout_points")})
                shown = ", ".join(f"{n} = {show_toml_value(row[n])}" for n in row
                                  if row[n] != neutral[n])  # fmt: skip
                probes.append((f"factors ({shown})", row, "these levels cannot run together"))
    seen = set()
    for key, row, what in probes:
        ident = tuple(row[n] for n in FACTOR_NAMES)
        if ident not in seen:
            seen.add(ident)
            _probe(spec, source, key, row, what)


def _levels(spec: StudySpec, name: str) -> list:
    lv = spec.factors[name]
    return list(lv.grid) if lv.grid is not None else list(lv.uniform)


def _extremes(spec: StudySpec, name: str) -> tuple:
    vals = _levels(spec, name)
    return (min(vals), max(vals))


def _probe(spec: StudySpec, source: str, key: str, values: dict, what: str = "") -> None:
    """Build the run of factor ``values`` (see the module docstring); refuse it in one line
    naming ``key`` if it cannot run."""
    from scenarios.study.chunk import free_rows, goal_prediction, intrinsics_factors, panda_scenario
    from scenarios.study.problem import base_points, problem

    row = {"run": 0, "seed": int(spec.seeds(0, 1)[0]), **values}
    try:
        prob = problem(spec, row, base_points(spec))
        if prob.invalid is not None:  # a run that cannot start is a row (law_undefined)
            return
        if row["world"] == "free_camera":
            free_rows(replace(spec, steps=2), [row], [prob])
        else:
            scn = replace(
                spec.scenario_for(row["world"]), intrinsics_factors=intrinsics_factors(row)
            )
            goal_prediction(prob.X[None], prob.gamma[None], scn.camera.intrinsics,
                            estimated_intrinsics(scn))  # fmt: skip
            panda_scenario(spec, row, prob)
    except _FAILURES as exc:
        msg = " ".join(str(exc).split())
        kind = "" if isinstance(exc, IBVSError) else f"{type(exc).__name__}: "
        raise ConfigurationError(
            f"{source}: {key}: {what or 'cannot run'}" + f" ({kind}{msg})"
        ) from None


def _check_layouts(spec: StudySpec, source: str) -> None:
    """The largest random layout size fits the base's camera (module docstring)."""
    n = max(int(v) for v in _levels(spec, "layout_points"))
    if n == 0 or layout_share(spec, n) >= MIN_LAYOUT_SHARE:
        return
    lo, hi = 3, n  # layout_share(lo) is taken as enough (3: none fits), not hi
    while hi - lo > 1:
        mid = (lo + hi) // 2
        lo, hi = (mid, hi) if layout_share(spec, mid) >= MIN_LAYOUT_SHARE else (lo, mid)
    cam = spec.base.camera
    fits = f"at most {lo} points fit" if lo >= 4 else "no random layout fits"
    raise ConfigurationError(
        f"{source}: factors.layout_points = {show_toml_value(n)}: a random layout of {n} points "
        f"(≥ 20 px apart, well conditioned) comes out of {100 * layout_share(spec, n):.1f} % of "
        f"the draws on the base's {cam.width}×{cam.height} camera (at least "
        f"{100 * MIN_LAYOUT_SHARE:g} % needed): {fits}"
    )


def layout_share(spec: StudySpec, n: int) -> float:
    """The share of draws that give a random layout of n points (fixed seed)."""
    from scenarios.study.problem import draw_layout

    rng = np.random.default_rng([n, 20030])
    return sum(draw_layout(spec, n, rng)[1] for _ in range(LAYOUT_PROBE_DRAWS)) / LAYOUT_PROBE_DRAWS
