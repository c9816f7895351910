"""The command line of every scenario script: options, what-if overrides, one-line errors.

Bad input ends with exit status 2 and one line on stderr, checked before any work starts; a run
stopped by Ctrl-C, SIGTERM or SIGHUP ends as ``interrupted`` with its outputs written, and exit
status 130 (128 + SIGINT), however many signals came: the first one ends the run, the later
ones are ignored (:func:`handle_termination`). The last line says which files were written,
and only those. An output that could not be written (a full disk, a failed recording) is one
line on stderr and exit status 1.
"""

from __future__ import annotations

import argparse
import math
import signal
import sys
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path

from controllers.depth import ConstantDepth, PerturbedDepth, ScaledDepth
from controllers.errors import ConfigurationError, IBVSError
from controllers.ibvs import ConstantGain, InteractionChoice
from controllers.sensors import check_noise
from scenarios.core.outputs import OutputWriteError, check_name
from scenarios.core.plan import RunOptions, make_plan
from scenarios.core.runner import DEFAULT_OUT, STOP, execute
from scenarios.core.scenario import Scenario


class OneLineParser(argparse.ArgumentParser):
    """argparse, but a bad command line is one line on stderr (no usage dump), exit 2."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {' '.join(str(message).split())} (see --help)\n")


# --- argument types: every script's values are checked at parsing, one line on error --------
def _typed(convert: Callable, ok: Callable, expected: str) -> Callable[[str], object]:
    def parse(text: str):
        try:
            value = convert(text)
        except (TypeError, ValueError):
            raise argparse.ArgumentTypeError(f"expected {expected}, got {text!r}") from None
        if not ok(value):
            raise argparse.ArgumentTypeError(f"expected {expected}, got {text!r}")
        return value

    parse.__name__ = expected  # argparse names the type in its messages
    return parse


#: argparse types: an integer ≥ 1 / ≥ 0, a finite number > 0 / ≥ 0, a fraction in [0, 1)
positive_int = _typed(int, lambda v: v >= 1, "an integer ≥ 1")
nonnegative_int = _typed(int, lambda v: v >= 0, "an integer ≥ 0")
positive_float = _typed(float, lambda v: math.isfinite(v) and v > 0, "a finite number > 0")
nonnegative_float = _typed(float, lambda v: math.isfinite(v) and v >= 0, "a finite number ≥ 0")
unit_fraction = _typed(float, lambda v: 0 <= v < 1, "a number in [0, 1)")
finite_float = _typed(float, math.isfinite, "a finite number")


def out_dir(text: str) -> Path:
    """argparse type of ``--out``: a non-empty path to a folder that exists or can be made and
    is writable (so a run never finds out at its end that it cannot write)."""
    if not str(text).strip():
        raise argparse.ArgumentTypeError("--out must name a folder, got an empty path")
    try:
        return check_out_dir(Path(text))
    except ConfigurationError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def argument_parser(description: str, default_steps: int | None = None) -> argparse.ArgumentParser:
    p = OneLineParser(description=description)
    from scenarios.recording import add_rerun_args

    add_rerun_args(p)  # Rerun's own --save, --connect, --url, --serve (rr.script_add_args)
    p.add_argument("--out", type=out_dir, default=DEFAULT_OUT, help="output folder (default: out/)")
    p.add_argument(
        "--steps",
        type=positive_int,
        default=default_steps,
        help="iteration cap (default: the scenario's)",
    )
    p.add_argument("--seed", type=nonnegative_int, default=0, help="seed of every random draw")
    p.add_argument(
        "--ideal-features",
        action="store_true",
        help="exact projection instead of rendering + OpenCV (fast)",
    )
    p.add_argument("--no-record", action="store_true", help="do not write the .rrd recording")
    p.add_argument(
        "--noise", type=nonnegative_float, default=None, help="Gaussian pixel noise σ (px)"
    )
    p.add_argument(
        "--image-every",
        type=positive_int,
        default=2,
        help="record the wrist image every N steps (2)",
    )
    g = p.add_argument_group("what-if overrides of the scenario (the question of the paper)")
    g.add_argument(
        "--constant-depth", type=float, metavar="Z", help="assume every point at Z m (ẑ_i = Z)"
    )
    g.add_argument(
        "--depth-scale",
        type=float,
        metavar="C",
        help="assume c × the true depths (never changes stability, §III-A.2)",
    )
    g.add_argument(
        "--depth-error",
        type=float,
        metavar="D",
        help="assume the true depths with a seeded per-point error |ε_i| ≤ D",
    )
    g.add_argument("--gain", type=float, metavar="λ", help="constant gain λ (1/s)")
    g.add_argument(
        "--interaction",
        choices=[c.value for c in InteractionChoice],
        help="which L̂: desired, current or mean",
    )
    g.add_argument(
        "--intrinsics",
        type=float,
        nargs=4,
        metavar=("FX", "FY", "CX", "CY"),
        help="K̂ = K with fx, fy, cx, cy multiplied by these factors",
    )
    return p


def apply_overrides(scn: Scenario, args: argparse.Namespace) -> Scenario:
    """The scenario with the command line's what-if overrides (all optional)."""
    changes: dict = {}
    depths = [
        a
        for a in ("constant_depth", "depth_scale", "depth_error")
        if getattr(args, a, None) is not None
    ]
    if len(depths) > 1:
        raise ConfigurationError(f"choose one depth override, got {depths}")
    if getattr(args, "constant_depth", None) is not None:
        changes["depth"] = ConstantDepth(args.constant_depth)
    if getattr(args, "depth_scale", None) is not None:
        changes["depth"] = ScaledDepth(args.depth_scale)
    if getattr(args, "depth_error", None) is not None:
        changes["depth"] = PerturbedDepth.draw(scn.target.n_points, args.depth_error, args.seed)
    if getattr(args, "gain", None) is not None:
        changes["gain"] = ConstantGain(args.gain)
    if getattr(args, "interaction", None) is not None:
        changes["choice"] = InteractionChoice.parse(args.interaction)
    if getattr(args, "intrinsics", None) is not None:
        changes["intrinsics_factors"] = tuple(float(f) for f in args.intrinsics)
    if changes:
        changes["expected"] = None  # what the scenario was meant to show no longer applies
    return replace(scn, **changes)


def check_out_dir(out: Path) -> Path:
    """An output folder that exists or can be made, and is writable (checked before any work)."""
    import os

    if not str(out).strip():
        raise ConfigurationError("--out must name a folder, got an empty path")
    out = Path(out)
    probe = out
    try:
        while not probe.exists():
            probe = probe.parent
    except (OSError, ValueError) as exc:  # a NUL byte, a name too long, ...
        raise ConfigurationError(f"--out {str(out)!r}: not a usable path ({exc})") from None
    if not probe.is_dir():
        raise ConfigurationError(f"--out {out}: {probe} is a file, not a folder")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise ConfigurationError(f"--out {out}: {probe} is not writable")
    return out


def options_from_args(args: argparse.Namespace) -> RunOptions:
    if args.seed < 0:
        raise ConfigurationError(f"--seed must be ≥ 0, got {args.seed}")
    if args.steps is not None and args.steps < 1:
        raise ConfigurationError(f"--steps must be ≥ 1, got {args.steps}")
    if args.image_every < 1:
        raise ConfigurationError(f"--image-every must be ≥ 1, got {args.image_every}")
    if args.noise is not None:
        check_noise(args.noise)  # finite, ≥ 0 and not beyond any image
    return RunOptions(
        out=check_out_dir(args.out),
        steps=args.steps,
        seed=args.seed,
        ideal_features=args.ideal_features,
        record=not args.no_record,
        noise_px=args.noise,
        image_every=args.image_every,
        quiet=False,
        sinks=_sinks(args),
    )


def _sinks(args: argparse.Namespace):
    """Rerun's --save / --connect / --serve of the command line (None: only the .rrd)."""
    from scenarios.recording import rerun_sinks

    return rerun_sinks(args) if hasattr(args, "serve") else None


#: the signals that end a run like Ctrl-C
TERMINATING = tuple(
    s for s in (signal.SIGINT, signal.SIGTERM, getattr(signal, "SIGHUP", None)) if s is not None
)
_received: list[str] = []  # the signal that ended this process's run, once one has


def _ignore(signum, frame) -> None:
    """A signal after the first: nothing to do (the run is already ending)."""


def _terminate(signum, frame):
    """The first SIGINT/SIGTERM/SIGHUP ends the run like Ctrl-C (its outputs written): a run
    in progress answers it at its next step (scenarios.core.runner.STOP), anything else gets a
    KeyboardInterrupt now. Every later one is ignored until the process ends, so the wind-down
    (the recorder's close, the commit) completes, and the exit status stays 130 even during
    the interpreter's exit."""
    for sig in TERMINATING:  # a Python no-op, not SIG_IGN: a signal already caught by the C
        # handler but not yet dispatched would otherwise raise "Signal N ignored due to race
        # condition" (OSError) wherever the interpreter is, e.g. inside a thread's wait
        signal.signal(sig, _ignore)
    name = signal.Signals(signum).name
    _received.append(name)
    if not STOP.request(name):
        raise KeyboardInterrupt(name)


def keep_ignoring() -> None:
    """An interrupted process ignores SIGINT/SIGTERM/SIGHUP until it ends (SIG_IGN, set at the
    end of its work: the interpreter's exit resets a Python handler to the default, which a late
    signal would then kill with; no signal is left caught-but-undispatched by then)."""
    if _received:
        for sig in TERMINATING:
            signal.signal(sig, signal.SIG_IGN)


def handle_termination() -> dict:
    """SIGINT, SIGTERM and SIGHUP (Ctrl-C, ``timeout``, ``docker stop``, a closed terminal)
    end the run as Ctrl-C does, once (:func:`_terminate`); the handlers that were in place."""
    _received.clear()
    STOP.take()
    return {sig: signal.signal(sig, _terminate) for sig in TERMINATING}


def interrupted_line(prog: str, written: Sequence[Path], out: Path, failed: str | None) -> str:
    """The one line of an interrupted command: the signal, the files written (those that
    exist), what failed."""
    why = f" ({_received[0]})" if _received else ""
    there = [str(p) for p in written if Path(p).exists()]
    said = (
        f"written: {', '.join(there)}"
        if there
        else f"nothing written (the outputs in {out} are as they were)"
    )
    return f"{prog}: interrupted{why}; {said}" + (
        f"; the recording failed: {failed}" if failed else ""
    )


def run_scenarios(
    parser: argparse.ArgumentParser,
    scenarios: Sequence[Scenario],
    args: argparse.Namespace,
    *,
    options: RunOptions | None = None,
    done: Callable | None = None,
) -> int:
    """Validate everything and plan every run (each refusal before any work), then execute
    each plan; the exit status. ``options``: instead of the command line's
    (:func:`options_from_args`); ``done``: called with each run's
    :class:`~scenarios.core.runner.RunResult`."""
    try:
        opts = options_from_args(args) if options is None else options
        plans = [make_plan(apply_overrides(s, args), opts) for s in scenarios]
        for plan in plans:
            check_name(opts.out, plan.name)
    except ConfigurationError as exc:
        parser.error(str(exc))
    except IBVSError as exc:  # e.g. RenderingUnavailableError: its name says what is missing
        parser.error(f"{type(exc).__name__}: {exc}")
    previous = handle_termination()
    written: list[Path] = []
    try:
        return _run_plans(parser, plans, opts, args, written, done)
    except KeyboardInterrupt as exc:
        written += getattr(exc, "written", ())
        failed = getattr(exc, "recording_error", None)
        print(interrupted_line(parser.prog, written, opts.out, failed), file=sys.stderr)
        return 130
    finally:
        if not _received:
            for sig, handler in previous.items():
                signal.signal(sig, handler)
        keep_ignoring()


def _run_plans(parser, plans, opts: RunOptions, args, written: list[Path], done=None) -> int:
    recordings = []
    for plan in plans:
        try:
            res = execute(plan, opts)
        except OutputWriteError as exc:  # a full disk, a failed recording: say what was written
            print(f"{parser.prog}: error: {type(exc).__name__}: {exc}", file=sys.stderr)
            return 1
        except IBVSError as exc:  # bad set-up (e.g. an unreachable pose): say it, no traceback
            print(f"{parser.prog}: error: {type(exc).__name__}: {exc}", file=sys.stderr)
            return 2
        written += [p for p in (res.json_path, res.rrd_path) if p is not None]
        if done is not None:
            done(res)
        print(f"   → {res.json_path}" + (f", {res.rrd_path}" if res.rrd_path else ""))
        if res.rrd_path is not None:
            recordings.append(str(res.rrd_path))
    if recordings:
        print(
            f"Open the recording{'s' if len(recordings) > 1 else ''} with:  uv run rerun "
            + " ".join(recordings)
        )
    if opts.sinks is not None:
        from scenarios.recording import teardown

        teardown(args)
    return 0
