"""Progress bars for the scripts that run longer than a few seconds (tqdm), quiet when the
output is not a terminal (tests, CI, pipes, redirected logs)."""

from __future__ import annotations

import sys


def interactive() -> bool:
    """True when both stdout and stderr are terminals."""
    return bool(sys.stdout.isatty() and sys.stderr.isatty())


def progress(iterable=None, *, total: int | None = None, desc: str = "", unit: str = "it"):
    """``tqdm(iterable)`` on stderr, disabled unless :func:`interactive`; also usable as a
    manual bar (``bar.update(n)``, ``bar.set_postfix_str(...)``, ``bar.close()``)."""
    from tqdm import tqdm

    return tqdm(
        iterable,
        total=total,
        desc=desc,
        unit=unit,
        disable=not interactive(),
        leave=False,
        dynamic_ncols=True,
        file=sys.stderr,
    )
