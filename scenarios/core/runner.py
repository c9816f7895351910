"""The one runner: a scenario → its plan → the servo loop (or certify-then-servo) → one JSON
summary and one Rerun recording.

``run(scenario, RunOptions(...))`` resolves the scenario once (:func:`scenarios.core.plan
.make_plan`: every refusal before any work), prints the prediction before moving, then executes
the plan:

* no ``[estimation]``: the servo loop (:func:`controllers.servo.servo`) from the start pose;
* ``[estimation]``: certify-then-servo (:mod:`controllers.exploration`): explore with a short
  known translation, estimate ẑ*, certify it or refuse, go back, then servo with the certified
  estimate. A refusal ends the run as ``not_certified`` without servoing blind.

Both write the same outputs (:class:`scenarios.core.outputs.OutputFiles`: lock, temporary
names, one commit), the same JSON schema (:mod:`scenarios.core.summary`; ``estimation`` is null
for a plain servo) and one recording in the same layout (the exploration's steps first, the
servo's after them on the same ``step`` timeline). Every end of a run (any outcome, an error,
Ctrl-C, SIGTERM, SIGHUP) leaves complete, valid outputs. Deterministic under the seed.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from controllers.errors import IBVSError
from controllers.exploration import ExplorationResult, certified_source, explore, known_pose
from controllers.outcome import Outcome
from controllers.servo import ServoResult, Trace, prepare, servo, unserved
from controllers.stability import StabilityVerdict
from scenarios.core.outputs import OutputFiles
from scenarios.core.plan import RunOptions, RunPlan, estimated_intrinsics, make_plan
from scenarios.core.scenario import Scenario
from scenarios.core.summary import console_summary, header, markdown, run_summary

__all__ = ["DEFAULT_OUT", "RunOptions", "RunResult", "estimated_intrinsics", "execute", "run"]

DEFAULT_OUT = Path("out")


@dataclass(frozen=True, eq=False)
class RunResult:
    """A finished run: the servo's result, the exploration (None: no estimation phase) and the
    guess it replaced, the JSON summary and the paths written (None: not written)."""

    scenario: str
    result: ServoResult
    summary: dict
    rrd_path: Path | None
    json_path: Path | None
    exploration: ExplorationResult | None = None
    guess: StabilityVerdict | None = None

    @property
    def outcome(self) -> Outcome:
        return self.result.outcome

    @property
    def outcome_iteration(self) -> int | None:
        return self.result.outcome_iteration

    @property
    def iterations(self) -> int:
        return self.result.iterations

    @property
    def trace(self) -> Trace:
        return self.result.trace

    @property
    def prediction(self) -> StabilityVerdict:
        return self.result.prediction


class FaultLog:
    """Observer counting the fault events of the measurements (``Measurement.events``)."""

    def __init__(self) -> None:
        self.counts: dict[str, int] = {}
        self.first: dict[str, int] = {}

    def start(self, setup) -> None:
        pass

    def step(self, rec) -> None:
        for ev in rec.measurement.events:
            kind = ev.split(":")[0]
            self.counts[kind] = self.counts.get(kind, 0) + 1
            self.first.setdefault(kind, rec.iteration)

    def end(self, result) -> None:
        pass

    def events(self) -> dict:
        return {k: {"count": n, "first_iteration": self.first[k]} for k, n in self.counts.items()}


def run(scn: Scenario, opts: RunOptions | None = None, *, servo_depth=None) -> RunResult:
    """Run one scenario; writes ``<out>/<name>.json`` (and ``.rrd`` when recording).

    ``servo_depth``: certify-then-servo only — servo with this depth model instead of the
    certified estimate (the reference that measures the rendered-detection floor from the same
    start); the exploration and the certificate are unchanged."""
    opts = RunOptions() if opts is None else opts
    return execute(make_plan(scn, opts), opts, servo_depth=servo_depth)


def execute(plan: RunPlan, opts: RunOptions, *, servo_depth=None) -> RunResult:
    """Execute a plan (see the module docstring) and write its outputs."""
    outputs = None if opts.out is None else OutputFiles(opts.out, plan.name, opts.record)
    if outputs is not None:
        outputs.acquire()
    try:
        faults = FaultLog()
        result, exploration, guess = _execute(plan, opts, outputs, faults, servo_depth)
        summary = run_summary(plan, result, exploration, guess, faults.events())
        if outputs is not None:
            outputs.commit(summary)
    finally:
        if outputs is not None:
            outputs.release()
    if not opts.quiet:
        print(console_summary(summary))
    if result.outcome is Outcome.INTERRUPTED:
        raise KeyboardInterrupt
    rrd = None if outputs is None or not opts.record else outputs.rrd_path
    json_path = None if outputs is None else outputs.json_path
    return RunResult(plan.name, result, summary, rrd, json_path, exploration, guess)


def _execute(plan: RunPlan, opts: RunOptions, outputs, faults: FaultLog, servo_depth):
    """Build the rig, prepare, then servo or certify-then-servo: (result, exploration, guess)."""
    rig = plan.make_rig()
    try:
        setup = prepare(
            rig,
            plan.sensor,
            plan.depth,
            plan.law,
            plan.rule,
            plan.T_world_cam_star,
            plan.T_world_cam_start,
            plan.K_hat,
        )
        if not opts.quiet:
            print(header(plan, setup))
        recorder = None
        if outputs is not None and opts.record:
            recorder = _recorder(plan, opts, rig, outputs.rrd_tmp)
        observers = [faults] + ([] if recorder is None else [recorder])
        if plan.estimation is None:
            return servo(rig, plan.sensor, setup, observers, seed=plan.seed), None, None
        return _certify_then_servo(plan, rig, setup, observers, recorder, servo_depth)
    finally:
        rig.close()


def _recorder(plan: RunPlan, opts: RunOptions, rig, rrd_path: Path):
    from scenarios.recording import recorder_observer

    def text(setup, result, exploration=None):
        return markdown(plan, setup.prediction, result, exploration)

    return recorder_observer(
        plan,
        rig,
        rrd_path,
        opts.image_every,
        opts.record_threaded,
        text,
        **({} if opts.sinks is None else {"sinks": opts.sinks}),
    )


def _certify_then_servo(plan: RunPlan, rig, setup, observers, recorder, servo_depth):
    """Explore, estimate and certify ẑ* (or refuse), then servo with it from the start pose.
    Every observer is started before exploring and always ended."""
    for obs in observers:
        obs.start(setup)
    rng = np.random.default_rng(plan.seed)
    observe = None if recorder is None else recorder.explore_step
    try:
        ex = explore(rig, plan.sensor, setup, plan.estimation, rng, observe)
    except KeyboardInterrupt:
        return _unserved(observers, setup, Outcome.INTERRUPTED, "interrupted"), None, None
    except IBVSError as exc:
        msg = f"{type(exc).__name__}: {exc}"
        return _unserved(observers, setup, Outcome.ERROR, msg), None, None
    if not ex.certified:
        if recorder is not None:
            recorder.refused(ex)
        return _unserved(observers, setup, Outcome.NOT_CERTIFIED, None), ex, setup.prediction
    depth = certified_source(plan.law.choice, ex, known_pose(rig, ex.frame))
    servo_setup = prepare(
        rig,
        plan.sensor,
        depth if servo_depth is None else servo_depth,
        plan.law,
        plan.rule,
        plan.T_world_cam_star,
        ex.frame.T_world_cam,
        plan.K_hat,
    )
    if recorder is not None:
        recorder.servo_phase(servo_setup, ex)
    result = servo(rig, plan.sensor, servo_setup, observers, seed=plan.seed)
    return result, ex, setup.prediction


def _unserved(observers, setup, outcome: Outcome, error: str | None) -> ServoResult:
    """A run that ended before its servo: the result, every observer ended with it."""
    result = unserved(setup, outcome, error)
    first = None
    for obs in observers:
        try:
            obs.end(result)
        except BaseException as exc:  # closing must reach every observer
            first = first or exc
    if first is not None:
        raise first
    return result
