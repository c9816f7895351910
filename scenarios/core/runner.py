"""Wiring: a :class:`scenarios.core.scenario.Scenario` → rig, sensor, law, depth source, observers →
the one servo loop (:mod:`controllers.servo`) → a JSON summary and a Rerun recording.

``run(scenario, RunOptions(...))`` builds the world the scenario names (the MuJoCo Panda or the
free-flying camera), prints the prediction before moving, runs the loop and writes
``<out>/<name>.json`` (and ``<out>/<name>.rrd`` when recording). Everything is deterministic
under the seed.

Outputs (:class:`RunOutputs`): nothing lost, nothing half-written. The run takes a lock file
``<out>/.<name>.lock`` (another live run of the same name into the same folder is a clear
ConfigurationError, before any work); the recording and the JSON are written under temporary
names (``.<name>.<pid>.partial.rrd/.json``) and renamed into place together when both are
complete, with signals held off during the renames. So every end of a run (converged, any
outcome, an error, Ctrl-C, SIGTERM, SIGHUP: the loop ends those as ``interrupted``) leaves
complete, valid outputs, and a run that never got to its end (a bad set-up, an exception)
leaves the previous ones untouched. A ``--no-record`` run removes a stale ``<name>.rrd``.
"""

from __future__ import annotations

import json
import math
import os
import signal
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from controllers.errors import ConfigurationError
from controllers.lie import offset_pose
from controllers.outcome import Outcome, departure_iteration
from controllers.sensors import FaultConfig, IdealSensor, check_noise, with_faults, with_noise
from controllers.servo import ServoResult, ServoSetup, Trace, prepare, servo
from controllers.stability import StabilityVerdict
from scenarios.core.scenario import Scenario

DEFAULT_OUT = Path("out")


@dataclass(frozen=True)
class RunOptions:
    """Choices common to every run (the command line's). ``out`` None: write nothing (the
    result is returned); the command line writes to ``out/`` by default."""

    out: Path | None = None
    steps: int | None = None
    seed: int = 0
    #: exact projection instead of rendering + OpenCV (always so for the free camera)
    ideal_features: bool = False
    record: bool = True
    #: log from a worker thread (True) or in the control loop itself (False)
    record_threaded: bool = True
    #: log the wrist image every this many steps (JPEG)
    image_every: int = 2
    noise_px: float | None = None
    quiet: bool = True
    #: where else the recording streams (RerunSinks of --save / --connect /
    #: --serve); None: only the .rrd in ``out``
    viewer: object | None = None


@dataclass(frozen=True, eq=False)
class RunResult:
    """A finished run: the engine's result plus what the scenario layer wrote."""

    scenario: str
    result: ServoResult
    summary: dict
    rrd_path: Path | None
    json_path: Path | None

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


# --- the parts ------------------------------------------------------------------------------
def _rendered(scn: Scenario, opts: RunOptions) -> bool:
    return scn.world == "panda" and scn.features == "rendered" and not opts.ideal_features


def build_rig(scn: Scenario, seed: int = 0):
    """The camera rig the scenario names (a MuJoCo world is built only for the Panda)."""
    if scn.world == "free_camera":
        from sim.free_camera import FreeCamera

        return FreeCamera(
            scn.target.points_in(scn.T_world_target),
            scn.camera.intrinsics,
            scn.camera.width,
            scn.camera.height,
            scn.control_period,
            scn.integrator,
        )
    from sim.panda_rig import PandaRig, build_kinematics
    from sim.world import World, WorldConfig

    world = World(
        WorldConfig(
            target=scn.target,
            T_world_target=scn.T_world_target,
            camera=scn.camera,
            control_period=scn.control_period,
            seed=seed,
        )
    )
    faults = getattr(scn, "faults", None)
    limit = None if faults is None else faults.joint_velocity_limit
    return PandaRig(world, build_kinematics(), scn.dls, joint_velocity_limit=limit)


def build_sensor(scn: Scenario, opts: RunOptions):
    """Ideal projection or rendered dots, plus the scenario's (or the options') pixel noise,
    behind the scenario's fault wrappers (controllers.sensors.with_faults)."""
    noise = scn.noise_px if opts.noise_px is None else opts.noise_px
    faults = check_faults(scn)
    if _rendered(scn, opts):
        from sim.dot_sensor import DotSensor

        return with_faults(
            with_noise(DotSensor(scn.camera.width, scn.camera.height), noise), faults
        )
    return with_faults(with_noise(IdealSensor(), noise), faults)


def start_pose(scn: Scenario) -> np.ndarray:
    return offset_pose(scn.T_world_cam_star, scn.initial_translation, scn.initial_rotation)


def estimated_intrinsics(scn: Scenario):
    fx, fy, cx, cy = scn.intrinsics_factors
    return scn.camera.intrinsics.scaled(fx=fx, fy=fy, cx=cx, cy=cy)


def _is_int(v) -> bool:
    return isinstance(v, int | np.integer) and not isinstance(v, bool)


def check_options(opts: RunOptions) -> int | None:
    """Validate the options before anything is built; returns the step override."""
    if opts.steps is not None and (not _is_int(opts.steps) or opts.steps < 1):
        raise ConfigurationError(f"steps must be an integer ≥ 1, got {opts.steps!r}")
    if not _is_int(opts.image_every) or opts.image_every < 1:
        raise ConfigurationError(f"image_every must be an integer ≥ 1, got {opts.image_every!r}")
    if not _is_int(opts.seed) or opts.seed < 0:
        raise ConfigurationError(f"seed must be an integer ≥ 0, got {opts.seed!r}")
    if opts.noise_px is not None:
        check_noise(opts.noise_px)
    if opts.out is not None and str(opts.out) == "":
        raise ConfigurationError("out must name a folder, got an empty path")
    return None if opts.steps is None else int(opts.steps)


def check_faults(scn: Scenario) -> FaultConfig | None:
    """The scenario's faults: a FaultConfig or None; the joint drive only on the Panda."""
    faults = getattr(scn, "faults", None)
    if faults is not None and not isinstance(faults, FaultConfig):
        raise ConfigurationError(f"faults must be a FaultConfig or None, got {faults!r}")
    if faults is not None and faults.joint_velocity_limit is not None and scn.world != "panda":
        raise ConfigurationError("joint_velocity_limit is a fault of the Panda's joint drives")
    return faults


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


# --- outputs: a lock, temporary names, one commit ------------------------------------------
class RunOutputs:
    """The files of one run in ``out`` (see the module docstring): lock, temporaries, commit."""

    def __init__(self, out: Path, name: str, record: bool) -> None:
        self.out, self.name, self.record = Path(out), name, record
        self.json_path = self.out / f"{name}.json"
        self.rrd_path = self.out / f"{name}.rrd"
        tag = f".{name}.{os.getpid()}.partial"
        self.rrd_tmp = self.out / f"{tag}.rrd"
        self.json_tmp = self.out / f"{tag}.json"
        self.lock = self.out / f".{name}.lock"
        self._locked = False

    def acquire(self) -> RunOutputs:
        """Make the folder and take the lock (ConfigurationError if a live run holds it)."""
        try:
            self.out.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ConfigurationError(f"out {self.out}: cannot create the folder: {exc}") from None
        for _ in range(2):
            try:
                fd = os.open(self.lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            except FileExistsError:
                holder = _lock_holder(self.lock)
                if holder is not None:
                    raise ConfigurationError(
                        f"out {self.out}: another run (pid {holder}) is writing {self.name!r} "
                        f"there (lock {self.lock.name}); wait for it or choose another --out"
                    ) from None
                self.lock.unlink(missing_ok=True)  # left by a run that was killed
                continue
            except OSError as exc:
                raise ConfigurationError(f"out {self.out}: not writable: {exc}") from None
            with os.fdopen(fd, "w") as f:
                f.write(str(os.getpid()))
            self._locked = True
            return self
        raise ConfigurationError(f"out {self.out}: could not take the lock {self.lock.name}")

    def commit(self, summary: dict) -> None:
        """Write the JSON, then rename the outputs into place (signals held off)."""
        text = json.dumps(summary, indent=1, allow_nan=False)
        self.json_tmp.write_text(text)
        with _signals_held():
            if self.record:
                self.json_path.unlink(missing_ok=True)  # never a new .rrd beside an old JSON
                self.rrd_tmp.replace(self.rrd_path)
            else:
                self.rrd_path.unlink(missing_ok=True)  # a stale recording of an older run
            self.json_tmp.replace(self.json_path)

    def release(self) -> None:
        """Remove the temporaries (if the run did not commit) and the lock."""
        for p in (self.rrd_tmp, self.json_tmp):
            p.unlink(missing_ok=True)
        if self._locked:
            self.lock.unlink(missing_ok=True)
            self._locked = False


def _lock_holder(lock: Path) -> int | None:
    """The pid of the live process that holds ``lock`` (None: stale or unreadable)."""
    try:
        pid = int(lock.read_text().strip() or "0")
    except (OSError, ValueError):
        return None
    if pid <= 0:
        return None
    if pid == os.getpid():
        return pid
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return None
    except PermissionError:
        return pid
    return pid


_HELD = frozenset(
    {signal.SIGINT, signal.SIGTERM, *([signal.SIGHUP] if hasattr(signal, "SIGHUP") else [])}
)


class _signals_held:
    """Hold SIGINT/SIGTERM/SIGHUP while the outputs are renamed (delivered right after)."""

    def __enter__(self):
        self.old = signal.pthread_sigmask(signal.SIG_BLOCK, _HELD)

    def __exit__(self, *exc) -> None:
        signal.pthread_sigmask(signal.SIG_SETMASK, self.old)


# --- one run -------------------------------------------------------------------------------
def run(scn: Scenario, opts: RunOptions = RunOptions()) -> RunResult:
    """Run one scenario; writes ``<out>/<name>.json`` (and ``.rrd`` when recording)."""
    steps = check_options(opts) or scn.steps
    noise = scn.noise_px if opts.noise_px is None else opts.noise_px
    sensor = build_sensor(scn, opts)
    if _rendered(scn, opts):
        from sim._mujoco import require_rendering

        require_rendering()  # a bad MUJOCO_GL is said before any work
    outputs = None if opts.out is None else RunOutputs(opts.out, scn.name, opts.record)
    if outputs is not None:
        outputs.acquire()
    try:
        log = FaultLog()
        result, setup = _run(scn, opts, steps, noise, sensor, outputs, log)
        summary = _summary(scn, opts, setup, result, noise)
        summary["faults"] = None if scn.faults is None else scn.faults.to_dict()
        summary["fault_events"] = {
            k: {"count": n, "first_iteration": log.first[k]} for k, n in log.counts.items()
        }
        if outputs is not None:
            outputs.commit(summary)
    finally:
        if outputs is not None:
            outputs.release()
    if not opts.quiet:
        print(_console_summary(summary))
    if result.outcome is Outcome.INTERRUPTED:
        raise KeyboardInterrupt
    if outputs is None:
        return RunResult(scn.name, result, summary, None, None)
    rrd = outputs.rrd_path if opts.record else None
    return RunResult(scn.name, result, summary, rrd, outputs.json_path)


def _run(scn: Scenario, opts: RunOptions, steps: int, noise, sensor, outputs, log):
    """Build the rig, prepare, servo (recording into the temporary .rrd): (result, setup)."""
    rig = build_rig(scn, opts.seed)
    say = (lambda *a: None) if opts.quiet else print
    try:
        setup = prepare(
            rig,
            sensor,
            scn.depth,
            scn.law,
            scn.rule(steps, _rendered(scn, opts)),
            scn.T_world_cam_star,
            start_pose(scn),
            estimated_intrinsics(scn),
        )
        say(_header(scn, opts, setup, noise))
        observers = [log]
        if outputs is not None and opts.record:
            from scenarios.recording import recorder_observer

            observers.append(
                recorder_observer(
                    scn,
                    rig,
                    outputs.rrd_tmp,
                    opts.image_every,
                    opts.record_threaded,
                    lambda setup, res: _markdown(scn, setup.prediction, res),
                    **({} if opts.viewer is None else {"sinks": opts.viewer}),
                )
            )
        result = servo(rig, sensor, scn.depth, setup, observers, seed=opts.seed)
    finally:
        rig.close()
    return result, setup


def _header(scn: Scenario, opts: RunOptions, setup: ServoSetup, noise: float) -> str:
    features = "rendered + OpenCV" if _rendered(scn, opts) else "ideal projection"
    return "\n".join(
        [
            f"== {scn.name}: {scn.description}",
            f"   world: {scn.world} | depth: {setup.depth_description} | L̂: {scn.choice.value} "
            f"| features: {features}{f' + σ={noise:g} px noise' if noise else ''} | "
            f"K̂/K = {scn.intrinsics_factors} | seed {opts.seed}",
            f"   true desired depths z* = {_fmt_vec(setup.z_star)} m, "
            f"assumed ẑ* = {_fmt_vec(setup.z_hat_star)} m",
            "   " + setup.prediction.summary().replace("\n", "\n   "),
        ]
    )


def _fmt_vec(v, scale=1.0, nd=3) -> str:
    return "(" + ", ".join(f"{scale * x:+.{nd}f}" for x in v) + ")"


# --- summaries ----------------------------------------------------------------------------------
def _num(x) -> float | None:
    """A JSON number, or null for NaN / inf (strict JSON, RFC 8259)."""
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def _final_norm(a: np.ndarray) -> float | None:
    return _num(np.linalg.norm(a[-1])) if len(a) else None


def _summary(scn: Scenario, opts: RunOptions, setup: ServoSetup, res: ServoResult, noise) -> dict:
    tr = res.trace
    fe = tr.feature_error_px
    finite = fe[np.isfinite(fe)]
    return {
        "scenario": scn.name,
        "description": scn.description,
        "world": scn.world,
        "options": {
            "steps": setup.steps,
            "seed": opts.seed,
            "ideal_features": not _rendered(scn, opts),
            "noise_px": _num(noise),
            "control_period_s": scn.control_period,
            "interaction": scn.choice.value,
            "gain": repr(scn.gain),
            "depth": setup.depth_description,
            "intrinsics_factors": list(scn.intrinsics_factors),
            "initial_translation_m": list(scn.initial_translation),
            "initial_rotation_deg": [math.degrees(a) for a in scn.initial_rotation],
        },
        "K": setup.K.K.tolist(),
        "K_hat": setup.K_hat.K.tolist(),
        "s_star_pixels": setup.p_star.tolist(),
        "z_star": setup.z_star.tolist(),
        "z_hat_star": setup.z_hat_star.tolist(),
        "prediction": setup.prediction.to_dict(),
        "outcome": res.outcome.value,
        "outcome_iteration": res.outcome_iteration,
        "reason": res.reason,
        "expected": None if scn.expected is None else scn.expected.value,
        "iterations": res.iterations,
        "observed_stable": res.observed_stable,
        "prediction_agrees": res.prediction_agrees,
        "feature_error_px": {
            "initial": _num(finite[0]) if len(finite) else None,
            "min": _num(finite.min()) if len(finite) else None,
            "min_iteration": int(np.nanargmin(fe)) if len(finite) else None,
            "at_100": _num(fe[100]) if len(fe) > 100 else None,
            "final": _num(fe[-1]) if len(fe) else None,
        },
        "departure_iteration": departure_iteration(np.linalg.norm(tr.translation_error, axis=1)),
        "final_translation_error_mm": _num(1e3 * _final_norm(tr.translation_error))
        if len(fe)
        else None,
        "final_rotation_error_deg": _num(math.degrees(_final_norm(tr.rotation_error)))
        if len(fe)
        else None,
        "final_twist_norm": _final_norm(tr.twist),
        "interrupted": res.outcome is Outcome.INTERRUPTED,
        "error": res.error,
        "timings": {k: _num(v) for k, v in res.timings.items()},
    }


def _console_summary(s: dict) -> str:
    fe = s["feature_error_px"]
    agree = {True: "AGREES", False: "DISAGREES", None: "n/a"}[s["prediction_agrees"]]

    def f(x, fmt=".3g"):
        return "—" if x is None else format(x, fmt)

    return "\n".join(
        [
            f"   observed: {s['outcome'].upper()} at iteration {s['outcome_iteration']} "
            f"(of {s['iterations']} run, expected: {s['expected']}): {s['reason']}",
            f"   ‖s − s*‖: initial {f(fe['initial'])} px, min {f(fe['min'])} px "
            f"(it. {fe['min_iteration']}), at 100 {f(fe['at_100'])} px, final {f(fe['final'])} px",
            f"   final camera error: {f(s['final_translation_error_mm'])} mm, "
            f"{f(s['final_rotation_error_deg'])}°; final ‖v‖ {f(s['final_twist_norm'])}",
            f"   prediction {'STABLE' if s['prediction']['stable'] else 'UNSTABLE'} vs observation "
            f"{s['outcome']}: {agree}" + (f"  [{s['error']}]" if s["error"] else ""),
        ]
    )


def _markdown(scn: Scenario, prediction: StabilityVerdict, res: ServoResult | None) -> str:
    """The recording's summary: the observation first (once known), then the prediction."""
    lines = [f"# {scn.name}", "", scn.description, ""]
    if res is not None:
        agree = {True: "agrees", False: "DISAGREES", None: "n/a"}[res.prediction_agrees]
        fe = res.trace.feature_error_px
        lines += [
            "## Observation",
            "",
            f"- outcome: **{res.outcome.value}** at iteration {res.outcome_iteration}",
            f"- ‖s − s*‖ final: {fe[-1]:.3g} px (min {np.nanmin(fe):.3g} px)"
            if len(fe) and np.isfinite(fe).any()
            else "- no features",
            f"- prediction ({'stable' if prediction.stable else 'UNSTABLE'}) vs observation: "
            f"**{agree}**",
            "",
        ]
        if res.error:
            lines.insert(-1, f"- error: {res.error}")
    lines += ["## Prediction (analysis at s = s*)", "", "```", prediction.summary(), "```"]
    return "\n".join(lines)


def with_options(scn: Scenario, **changes) -> Scenario:
    """The scenario with some fields changed (validated again)."""
    return replace(scn, **changes)
