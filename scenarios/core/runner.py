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
Ctrl-C, SIGTERM, SIGHUP) leaves complete, valid outputs, or none. Deterministic under the seed.

* A stop request (:data:`STOP`: Ctrl-C, SIGTERM or SIGHUP through the command line's handler)
  is answered at a safe point: the loop's next step, or after the commit. An interrupted run
  raises :class:`Interrupted` (a KeyboardInterrupt) once its outputs are committed; it names
  the files written (none: interrupted before the commit).
* The recorder is behind a :class:`RecordingGuard`: a recording that fails (a project error
  or an OSError from a sink or the disk) ends the recording, not the run; the JSON is
  committed alone and :class:`~scenarios.core.outputs.OutputWriteError` says so, after it.
"""

from __future__ import annotations

import threading
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from controllers.errors import IBVSError
from controllers.exploration import ExplorationResult, certified_source, explore, known_pose
from controllers.outcome import Outcome
from controllers.servo import ServoResult, Trace, prepare, servo, unserved
from controllers.stability import StabilityVerdict
from scenarios.core.outputs import OutputFiles, OutputWriteError
from scenarios.core.plan import RunOptions, RunPlan, estimated_intrinsics, make_plan
from scenarios.core.scenario import Scenario
from scenarios.core.summary import console_summary, header, markdown, run_summary

__all__ = [
    "DEFAULT_OUT",
    "STOP",
    "Interrupted",
    "RecordingGuard",
    "RunOptions",
    "RunResult",
    "StopRequest",
    "estimated_intrinsics",
    "execute",
    "run",
]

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


class Interrupted(KeyboardInterrupt):
    """Ctrl-C, SIGTERM or SIGHUP ended the run of ``scenario``. ``written``: the files its
    commit put in place (empty: interrupted before it; the previous outputs are untouched);
    ``recording_error``: why the recording is not among them (None: it did not fail)."""

    def __init__(
        self, scenario: str, written: tuple[Path, ...] = (), recording_error: str | None = None
    ) -> None:
        super().__init__(scenario)
        self.scenario = scenario
        self.written = tuple(written)
        self.recording_error = recording_error


class StopRequest:
    """A request to stop the run in progress, answered at a safe point. While a run in the
    main thread answers requests (:meth:`answered`: from taking the lock to the commit), a
    signal handler calls :meth:`request` instead of raising KeyboardInterrupt; the loop's next
    step (or exploration period) raises it (:meth:`check`; the loop ends as ``interrupted``),
    and a request that came after the loop is raised once the outputs are committed. A
    KeyboardInterrupt raised by the handler itself lands anywhere: inside a queue's lock
    (which then stays held: the recorder's close waits for ever), or halfway through the
    close."""

    def __init__(self) -> None:
        self._depth = 0
        self._raised = False
        self.pending: str | None = None

    def request(self, why: str) -> bool:
        """Note a request to stop (True) if a run answers them now; False: none does (the
        caller raises KeyboardInterrupt itself)."""
        if self._depth == 0:
            return False
        self.pending = self.pending or why
        return True

    @contextmanager
    def answered(self):
        """The requests made meanwhile are answered by the run (main thread only)."""
        if threading.current_thread() is not threading.main_thread():
            yield
            return
        self._depth += 1
        try:
            yield
        finally:
            self._depth -= 1

    def check(self) -> None:
        """KeyboardInterrupt if a request is pending (once; in the main thread, whose run the
        request is for)."""
        if (
            self.pending is not None
            and not self._raised
            and threading.current_thread() is threading.main_thread()
        ):
            self._raised = True
            raise KeyboardInterrupt(self.pending)

    def take(self) -> str | None:
        """The pending request (None: none), cleared."""
        why, self.pending, self._raised = self.pending, None, False
        return why

    # the loop's observer: the request is answered after each step
    def start(self, setup) -> None:
        pass

    def step(self, rec) -> None:
        self.check()

    def end(self, result) -> None:
        pass


#: the process's stop requests (the command line's signal handler makes them)
STOP = StopRequest()


class RecordingGuard:
    """The recorder observer (:meth:`attach`) as the loop and the exploration see it. What it
    raises (a project error, e.g. controllers.errors.RecordingError, or an OSError from a sink
    or the disk) is kept in :attr:`error` and ends the recording, not the run: the guard stops
    calling it except for its ``end`` (which closes it), so the run goes on and its JSON is
    written. A KeyboardInterrupt goes through (the loop handles it)."""

    def __init__(self) -> None:
        self.error: str | None = None
        self._observer = None

    def attach(self, observer) -> RecordingGuard:
        self._observer = observer
        return self

    def _call(self, method: str, *args) -> None:
        observer = self._observer
        if method == "end":
            self._observer = None  # closed (or failed): never called again
        if observer is None or (self.error is not None and method != "end"):
            return
        try:
            getattr(observer, method)(*args)
        except (IBVSError, OSError) as exc:
            self.error = self.error or f"{type(exc).__name__}: {exc}"

    def start(self, setup) -> None:
        self._call("start", setup)

    def step(self, rec) -> None:
        self._call("step", rec)

    def end(self, result) -> None:
        self._call("end", result)

    def explore_step(self, step) -> None:
        self._call("explore_step", step)

    def refused(self, exploration) -> None:
        self._call("refused", exploration)

    def servo_phase(self, setup, exploration) -> None:
        self._call("servo_phase", setup, exploration)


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
    """Execute a plan (see the module docstring) and write its outputs. Raises
    :class:`Interrupted` for an interrupted run (after its commit) and
    :class:`~scenarios.core.outputs.OutputWriteError` when an output could not be written
    (after committing what could be: the JSON without a failed recording)."""
    outputs = None if opts.out is None else OutputFiles(opts.out, plan.name, opts.record)
    guard = None if outputs is None or not opts.record else RecordingGuard()
    try:
        try:
            with STOP.answered():
                try:
                    if outputs is not None:
                        outputs.acquire()
                    faults = FaultLog()
                    result, exploration, guess = _execute(
                        plan, opts, outputs, faults, guard, servo_depth
                    )
                    summary = run_summary(plan, result, exploration, guess, faults.events())
                    if outputs is not None:
                        outputs.commit(summary, recorded=guard is not None and guard.error is None)
                finally:
                    if outputs is not None:
                        outputs.release()
        finally:
            stopped = STOP.take()
        if not opts.quiet:
            print(console_summary(summary))
        failed = None if guard is None else guard.error
        if result.outcome is Outcome.INTERRUPTED or stopped is not None:
            raise Interrupted(plan.name, outputs.written if outputs else (), failed)
    except KeyboardInterrupt as exc:
        if isinstance(exc, Interrupted):
            raise
        written = outputs.written if outputs else ()
        raise Interrupted(plan.name, written, None if guard is None else guard.error) from None
    recorded = outputs is not None and opts.record and failed is None
    rrd = outputs.rrd_path if recorded else None
    json_path = None if outputs is None else outputs.json_path
    res = RunResult(plan.name, result, summary, rrd, json_path, exploration, guess)
    if failed is not None:
        raise OutputWriteError(
            f"the recording of {plan.name!r} failed ({failed}); written: {json_path} "
            "(without its recording)",
            (json_path,),
            res,
        )
    return res


def _execute(plan: RunPlan, opts: RunOptions, outputs, faults: FaultLog, guard, servo_depth):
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
        if guard is not None:
            recorder = guard.attach(_recorder(plan, opts, rig, outputs.rrd_tmp))
        observers = [faults] + ([] if recorder is None else [recorder]) + [STOP]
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

    def observe(step) -> None:
        if recorder is not None:
            recorder.explore_step(step)
        STOP.check()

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
