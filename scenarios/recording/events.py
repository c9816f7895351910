"""The run's end and its events for the recording: how the run ended (:class:`Ending`), one line
of the events log (:class:`Event`) and the events found in a run's series (:func:`run_events`:
the closest approach, leaving the goal, the outcome, each at its step).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controllers.errors import ConfigurationError
from controllers.outcome import DEPARTURE_FACTOR, Outcome, departure_iteration

#: Rerun's TextLog levels, least to most severe
LEVELS = ("TRACE", "DEBUG", "INFO", "WARN", "ERROR", "CRITICAL")
_GOOD = (Outcome.CONVERGED,)


def as_step(value, what: str = "a step") -> int:
    """``value`` as a step of the ``step`` timeline: an integer ≥ 0 (else ConfigurationError)."""
    if isinstance(value, bool) or not float(value).is_integer() or value < 0:
        raise ConfigurationError(f"{what} must be an integer ≥ 0, got {value!r}")
    return int(value)


@dataclass(frozen=True)
class Ending:
    """How a run ended, for the recording: the outcome, its iteration ``step`` (of the servo
    loop; None: undecided) and why."""

    outcome: Outcome | None
    step: int | None
    reason: str = ""


@dataclass(frozen=True)
class Event:
    """One line of the events log: at ``step`` (the ``step`` timeline), a Rerun TextLog level
    (:data:`LEVELS`), the text."""

    step: int
    level: str
    text: str


def run_end(result) -> Ending:
    """The :class:`Ending` of a finished servo run (controllers.servo.ServoResult)."""
    return Ending(result.outcome, result.outcome_iteration, result.reason)


def run_events(norms, translation_norms, end: Ending | None = None, offset: int = 0) -> list[Event]:
    """The events of a run from its series (index i = servo iteration i, at step offset + i):
    the closest approach (min ‖s − s*‖, px), leaving the goal (controllers.outcome
    .departure_iteration: ‖t‖ > 10 × its start, after the closest approach; ‖t‖ in m, shown
    in mm) and the outcome at its iteration ``end.step`` (None: the last one), sorted by step."""
    e = np.asarray(norms, float)
    t = np.asarray(translation_norms, float)
    out = []
    if e.size and np.isfinite(e).any():
        k = int(np.nanargmin(e))
        out.append(
            Event(
                offset + k,
                "INFO",
                f"closest approach: ‖s − s*‖ = {e[k]:.3g} px at step {offset + k} "
                f"(‖t‖ = {1e3 * t[k]:.3g} mm)",
            )
        )
        d = departure_iteration(t) if t.size else None
        if d is not None and d > k:
            out.append(
                Event(
                    offset + d,
                    "WARN",
                    f"left the goal at step {offset + d}: ‖t‖ = {1e3 * t[d]:.3g} mm > "
                    f"{DEPARTURE_FACTOR:g} × its start ({1e3 * t[0]:.3g} mm)",
                )
            )
    if end is not None and end.outcome is not None:
        step = offset + (len(e) - 1 if end.step is None else int(end.step))
        level = "INFO" if end.outcome in _GOOD else "ERROR"
        out.append(Event(step, level, f"outcome: {end.outcome.value} at step {step}: {end.reason}"))
    return sorted(out, key=lambda ev: ev.step)
