"""The one front door: every scenario file in scenarios/cases/ runs completely through
``scenarios/run.py`` with the outcome it declares; a section its world cannot honour is refused
in one line; and a scenario is resolved once (the plan), so it does not travel down the loop.
"""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import pytest

from controllers.errors import ConfigurationError
from scenarios.core.plan import RunOptions, make_plan
from scenarios.core.run_files import main
from scenarios.core.scenario_file import CASES_DIR, load_case, load_scenario

ROOT = Path(__file__).resolve().parent.parent
CASES = sorted(p.stem for p in CASES_DIR.glob("*.toml"))
#: cases whose outcome is also checked with rendered features and OpenCV in the loop (the
#: paper cases and the rescues; the demos and planar cases run rendered in test_closed_loop)
RENDERED = (
    "paper_unstable",
    "paper_stable",
    "rescue_offline",
    "rescue_online",
    "rescue_planar",
    "rescue_refused",
)
#: each rescue file → the case it rescues (same target, start and guess), whose criteria it uses
TWINS = {
    "rescue_offline": "paper_unstable",
    "rescue_online": "paper_unstable",
    "rescue_planar": "planar_red",
    "rescue_refused": "paper_unstable",
}


def run_file(name: str, out: Path, *extra: str) -> dict:
    """One case through the front door (in-process), its JSON summary."""
    assert main([str(CASES_DIR / f"{name}.toml"), "--no-record", "--out", str(out), *extra]) == 0
    return json.loads((out / f"{name}.json").read_text())


@pytest.mark.parametrize("name", CASES)
def test_every_case_file_runs_with_its_declared_outcome_ideal_features(name, tmp_path):
    scn = load_case(name)
    s = run_file(name, tmp_path, "--ideal-features")
    assert s["scenario"] == name and s["iterations"] >= 0
    assert (s["estimation"] is None) == (scn.estimation is None)
    if scn.expected is None:  # no claim: it still ends with a verdict of the physics
        assert s["outcome"] not in ("error", "law_undefined", "interrupted")
    else:
        assert s["outcome"] == scn.expected.value, s["reason"]


def twin_criteria(name: str, opts: RunOptions) -> dict:
    """The criteria the twin of rescue ``name`` is judged by under ``opts``, with the rescue's
    law (the floor is measured with the run's law: rescue_online servoes with CURRENT L̂), as
    the JSON reports them; the budget (``steps``) is each file's own."""
    rescue, twin = load_case(name), load_case(TWINS[name])
    law = {"choice": rescue.choice, "gain": rescue.gain, "limit": rescue.limit}
    crit = make_plan(dataclasses.replace(twin, **law), opts).settings["criteria"]
    return {k: v for k, v in crit.items() if k != "max_iterations"}


@pytest.mark.parametrize("name", sorted(TWINS))
def test_every_rescue_file_has_its_twins_criteria(name):
    rescue, twin = load_case(name), load_case(TWINS[name])
    assert rescue.criteria == twin.criteria and rescue.hold_convergence == twin.hold_convergence
    assert (rescue.target.name, rescue.initial_translation, rescue.initial_rotation) == (
        twin.target.name,
        twin.initial_translation,
        twin.initial_rotation,
    )
    assert repr(rescue.depth) == repr(twin.depth)  # the guess the rescue replaces


@pytest.mark.render
@pytest.mark.parametrize("name", RENDERED)
def test_paper_and_rescue_cases_keep_their_outcome_with_rendered_features(name, tmp_path):
    """With rendered features and OpenCV in the loop; every rescue (rescue_refused stays
    refused) at its twin's criteria: the same file criteria and the same measured rule."""
    scn = load_case(name)
    s = run_file(name, tmp_path)
    assert s["options"]["ideal_features"] is False
    floor = s["options"]["noise_floor"]
    assert floor is not None and floor["feature_px"] > 0
    assert s["outcome"] == scn.expected.value, s["reason"]
    if name in TWINS:
        crit = {k: v for k, v in s["options"]["criteria"].items() if k != "max_iterations"}
        assert crit == twin_criteria(name, RunOptions()), name
        if name != "rescue_refused":
            assert s["estimation"]["certified"] and s["observed_stable"] is True


UNHONOURED = {
    "integrator on the Panda": (
        'name = "x"\nworld = "panda"\nintegrator = "first_order"\n[target]\nkind = "paper"\n'
        'case = "stable"\n[depth]\nmodel = "paper"\n',
        "integrator",
    ),
    "rendered free camera": (
        'name = "x"\nworld = "free_camera"\nfeatures = "rendered"\n[target]\nkind = "paper"\n'
        'case = "stable"\n[depth]\nmodel = "paper"\n',
        "features",
    ),
    "joint drive fault on the free camera": (
        'name = "x"\nworld = "free_camera"\n[target]\nkind = "paper"\ncase = "stable"\n'
        '[depth]\nmodel = "paper"\n[faults]\njoint_velocity_limit = 0.5\n',
        "joint_velocity_limit",
    ),
}


@pytest.mark.parametrize("what", sorted(UNHONOURED))
def test_a_section_the_world_cannot_honour_is_refused_in_one_line(what, tmp_path):
    text, key = UNHONOURED[what]
    path = tmp_path / "x.toml"
    path.write_text(text)
    out = tmp_path / "out"
    done = subprocess.run(
        [sys.executable, str(ROOT / "scenarios" / "run.py"), str(path), "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    err = done.stderr.strip().splitlines()
    assert done.returncode == 2 and len(err) == 1 and key in err[0], done.stderr
    assert not out.exists()  # nothing was run


def test_the_python_api_refuses_what_the_world_cannot_honour():
    scn = load_case("free_paper_stable")
    with pytest.raises(ConfigurationError, match="features"):
        make_plan(dataclasses.replace(scn, features="rendered"), RunOptions())
    panda = load_case("paper_stable")
    with pytest.raises(ConfigurationError, match="integrator"):
        make_plan(dataclasses.replace(panda, integrator="first_order"), RunOptions())


# --- a scenario is resolved once ------------------------------------------------------------------
PROJECT = ("controllers", "sim", "scenarios")
LIBRARY = ("controllers", "sim")


def scenario_trace(scn, opts: RunOptions) -> tuple[list[tuple[str, str]], list[str]]:
    """Every call of the run that receives the scenario or one of its parts (the objects of its
    fields: target, camera, depth, law, criteria, poses, …) as an argument (``self`` counts):
    (callee module, caller module) of each, in call order, in the project's modules; and the
    modules of the calls that receive the Scenario object itself."""
    parts = {id(scn)}
    for f in dataclasses.fields(scn):
        v = getattr(scn, f.name)
        if v is not None and not isinstance(v, int | float | str | bool | tuple):
            parts.add(id(v))
    calls, whole = [], []

    def profile(frame, event, arg):
        if event != "call":
            return
        code = frame.f_code
        args = [
            frame.f_locals.get(n)
            for n in code.co_varnames[: code.co_argcount + code.co_kwonlyargcount]
        ]
        module = frame.f_globals.get("__name__", "?")
        if module.split(".")[0] not in PROJECT:
            return
        if any(a is not None and id(a) in parts for a in args):
            caller = frame.f_back.f_globals.get("__name__", "?") if frame.f_back else "?"
            calls.append((module, caller))
        if any(a is scn for a in args):
            whole.append(module)

    sys.setprofile(profile)
    try:
        from scenarios.core.runner import run

        run(scn, opts)
    finally:
        sys.setprofile(None)
    return calls, whole


def stays_and_climbs(calls: list[tuple[str, str]]) -> tuple[list[str], int]:
    """Consecutive calls in one module are one stay; a climb is a call into scenarios/ made
    from the library (controllers/, sim/): a callback back up."""
    mods = [m for m, _ in calls]
    stays = [m for i, m in enumerate(mods) if i == 0 or mods[i - 1] != m]
    climbs = sum(
        1
        for i, (m, c) in enumerate(calls)
        if m.split(".")[0] == "scenarios"
        and c.split(".")[0] in LIBRARY
        and (i == 0 or calls[i - 1][0] != m)
    )
    return stays, climbs


@pytest.mark.parametrize("name", ["paper_stable", "free_paper_unstable"])
def test_a_scenario_goes_down_once_file_plan_loop(name, tmp_path):
    """Traced through one period of the loop (every further period repeats its stays): at most
    30 stays and 3 climbs back up; the Scenario itself stops at the plan."""
    scn = load_scenario(CASES_DIR / f"{name}.toml")
    calls, whole = scenario_trace(scn, RunOptions(out=tmp_path, steps=1, ideal_features=True))
    stays, climbs = stays_and_climbs(calls)
    assert len(stays) <= 30 and climbs <= 3, (len(stays), climbs, stays)
    assert set(whole) <= {"scenarios.core.runner", "scenarios.core.plan", "scenarios.core.scenario"}
    # after the plan, nothing climbs back to the plan or the scenario
    last_plan = max(
        i for i, m in enumerate(stays) if m in ("scenarios.core.plan", "scenarios.core.scenario")
    )
    assert all(not m.startswith("scenarios.core.") for m in stays[last_plan + 1 :]), stays
