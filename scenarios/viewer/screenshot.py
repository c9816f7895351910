"""Screenshots of a recording in the real (native) Rerun viewer, headless: no X server, no GPU.

``screenshot(rrd, png, step)`` starts the viewer binary of the installed rerun-sdk (the
``rerun_cli`` package's ``rerun`` executable, not the Python wrapper, which would leave it
orphaned) with the recording on its command line, ``--headless``, bound to 127.0.0.1 only on a
free loopback port, and drives it with ``rerun.experimental.ViewerClient``: it waits for the
recording to load and for its views to settle, moves the cursor of the ``step`` timeline to
``step`` (paused), waits until two frames in a row are identical, and saves a PNG of the whole
viewer (the window's size in pixels, ``WxH``) and, with ``per_view``, one PNG per view
(``OUT_<view name>.png``). The viewer it started is always stopped, by its pid (terminate, then
kill). Every wait is bounded: ``timeout_s`` (seconds) bounds the waits for the viewer, and each
request to it is bounded by rerun (15 s). The viewer's output goes to ``OUT.log`` beside the PNG.

The viewer needs a Vulkan driver. Without a GPU, Mesa's software one (lavapipe) does, from
Debian's ``mesa-vulkan-drivers libvulkan1``, once per machine:

    apt-get install -y mesa-vulkan-drivers libvulkan1

    uv run python -m scenarios.viewer.screenshot REC.rrd OUT.png [STEP] [--per-view] [--size WxH]

Exit status 0 (the PNGs written are printed, one a line), 2 for bad input, 1 when the viewer is
unavailable (no Vulkan driver, it failed or timed out); an error is one line on stderr. Open the
PNGs and look at them: that is the point.
"""

from __future__ import annotations

import argparse
import contextlib
import ctypes
import math
import operator
import os
import re
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path

from controllers.errors import InvalidInputError, RenderingUnavailableError

#: where the Vulkan loader finds the drivers' manifests (ICD .json) on Linux
ICD_DIRS = (
    Path("/usr/share/vulkan/icd.d"),
    Path("/etc/vulkan/icd.d"),
    Path("/usr/local/share/vulkan/icd.d"),
)
VULKAN_LOADER = "libvulkan.so.1"
INSTALL_HINT = "apt-get install -y mesa-vulkan-drivers libvulkan1"
#: the timeline the cursor is moved on (the project's iteration counter)
TIMELINE = "step"
DEFAULT_SIZE = "1400x900"
_SIZE = re.compile(r"([1-9][0-9]{1,4})x([1-9][0-9]{1,4})")
_POLL_S = 0.25  # between two looks at the viewer (s)
_STOP_WAIT_S = 10.0  # after terminate, before kill (s); the same again after kill
_LOG_TAIL = 3  # lines of the viewer's log in an error message
_ANSI = re.compile(r"\x1b\[[0-9;]*[A-Za-z]")


def vulkan_available() -> tuple[bool, str]:
    """Whether a Vulkan driver is present: an ICD manifest (``VK_DRIVER_FILES`` /
    ``VK_ICD_FILENAMES``, else ``*.json`` under ``ICD_DIRS``) and the Vulkan loader
    ``libvulkan.so.1`` loadable. ``(True, "")``, or ``(False, why)`` with what to install.
    Linux only (the platform the project runs on); elsewhere ``(False, why)``."""
    if not sys.platform.startswith("linux"):
        return False, f"Vulkan driver check is for Linux only (this is {sys.platform})"
    listed = os.environ.get("VK_DRIVER_FILES") or os.environ.get("VK_ICD_FILENAMES")
    places = [Path(p) for p in listed.split(os.pathsep) if p] if listed else list(ICD_DIRS)
    manifests = [
        m
        for p in places
        for m in (sorted(p.glob("*.json")) if p.is_dir() else [p])
        if m.is_file() and m.suffix == ".json"
    ]
    if not manifests:
        where = "VK_DRIVER_FILES" if listed else ", ".join(str(d) for d in ICD_DIRS)
        return False, f"no Vulkan driver (no ICD .json in {where}); {INSTALL_HINT}"
    try:
        ctypes.CDLL(VULKAN_LOADER)
    except OSError as exc:
        return False, f"the Vulkan loader {VULKAN_LOADER} cannot be loaded ({exc}); {INSTALL_HINT}"
    return True, ""


def viewer_binary() -> Path:
    """The native viewer executable shipped in the installed rerun-sdk (``rerun_cli``)."""
    try:
        import rerun_cli
    except ImportError as exc:
        raise RenderingUnavailableError(f"rerun-sdk has no viewer binary ({exc})") from None
    exe = Path(rerun_cli.__file__).with_name("rerun.exe" if os.name == "nt" else "rerun")
    if not (exe.is_file() and os.access(exe, os.X_OK)):
        raise RenderingUnavailableError(f"no executable Rerun viewer at {exe}")
    return exe


def screenshot(
    rrd: Path,
    png: Path,
    step: int | None,
    *,
    size: str = DEFAULT_SIZE,
    per_view: bool = False,
    timeout_s: float = 120.0,
    on_start: Callable[[int], None] | None = None,
) -> list[Path]:
    """PNG(s) of the viewer showing ``rrd`` with the ``step`` cursor at ``step`` (module
    docstring); ``None``: the last step (or, without a ``step`` timeline, wherever playback
    is, paused). ``size``: the window, ``WxH`` pixels. ``on_start(pid)`` is called once the
    viewer process exists (the process is stopped before this returns or raises). The
    viewer's output goes to ``png.with_suffix('.log')``; its folder is made if missing.

    Returns the PNGs written: ``png``, then one per view with ``per_view``. Raises
    ``InvalidInputError`` for bad input (no such file, not a ``.png``, a bad size, a step
    outside the recording's ``step`` timeline) and ``RenderingUnavailableError`` (one line,
    with the tail of the log) when the viewer cannot run, fails or times out."""
    rrd, png = Path(rrd).resolve(), Path(png).resolve()
    step = _check_input(rrd, png, step, size, timeout_s)
    ok, why = vulkan_available()
    if not ok:
        raise RenderingUnavailableError(why)
    exe = viewer_binary()
    try:
        png.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InvalidInputError(f"cannot make the folder of {png}: {exc}") from None
    log = png.with_suffix(".log")
    port = _free_loopback_port()
    cmd = [str(exe), "--headless", "--bind", "127.0.0.1", "--port", str(port)]
    cmd += ["--window-size", size, str(rrd)]
    # RUST_LOG=error: the viewer shows warnings as notifications, which would cover the views.
    env = dict(os.environ, RUST_LOG="error", NO_COLOR="1")
    deadline = time.monotonic() + timeout_s
    with open(log, "wb") as out:
        proc = subprocess.Popen(
            cmd, stdin=subprocess.DEVNULL, stdout=out, stderr=subprocess.STDOUT, env=env
        )
    try:
        if on_start is not None:
            on_start(proc.pid)
        return _drive(proc, port, rrd, png, step, per_view, deadline)
    except InvalidInputError:
        raise
    except Exception as exc:
        _stop(proc)
        what = " ".join(str(exc).split()) or type(exc).__name__
        raise RenderingUnavailableError(
            f"screenshot of {rrd.name} failed: {what} (viewer log {log}: {_tail(log)})"
        ) from exc
    finally:
        _stop(proc)


class _ViewerFailed(RuntimeError):
    """The viewer exited, timed out or misbehaved (becomes RenderingUnavailableError)."""


def _check_input(rrd: Path, png: Path, step, size: str, timeout_s: float) -> int | None:
    """The checks of ``screenshot``'s arguments; ``step`` as an int (numpy integers too)."""
    if not rrd.is_file():
        raise InvalidInputError(f"{rrd}: no such recording file")
    if png.suffix.lower() != ".png":
        raise InvalidInputError(f"{png}: the output must be a .png file")
    if png.is_dir():
        raise InvalidInputError(f"{png} is a folder, not a .png file")
    if step is not None:
        try:
            if isinstance(step, bool):
                raise TypeError
            step = operator.index(step)
        except TypeError:
            raise InvalidInputError(f"step must be an integer or None, got {step!r}") from None
    if not isinstance(size, str) or not _SIZE.fullmatch(size):
        raise InvalidInputError(f"size must be WxH in pixels (e.g. {DEFAULT_SIZE}), got {size!r}")
    if not (isinstance(timeout_s, int | float) and math.isfinite(timeout_s) and timeout_s > 0):
        raise InvalidInputError(f"timeout_s must be a finite number > 0 (s), got {timeout_s!r}")
    return step


def _free_loopback_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _drive(proc, port, rrd, png, step, per_view, deadline) -> list[Path]:
    """Connect, wait for the load and the views, set the cursor, save the PNG(s)."""
    from rerun.experimental import ViewerClient

    def wait(what: str) -> None:  # one bounded pause of a polling loop
        if proc.poll() is not None:
            raise _ViewerFailed(f"the viewer exited (status {proc.returncode}) waiting for {what}")
        if time.monotonic() > deadline:
            raise _ViewerFailed(f"timed out waiting for {what}")
        time.sleep(_POLL_S)

    client = None
    while client is None:  # the viewer answers once its server listens
        try:
            candidate = ViewerClient.connect(f"rerun+http://127.0.0.1:{port}/proxy")
            candidate.get_state()
            client = candidate
        except Exception:
            wait("the viewer to answer on 127.0.0.1")
    while True:  # every recording loaded, with its timelines
        state = client.get_state()
        if state.recordings and all(r.timelines for r in state.recordings) and not state.loading:
            break
        wait(f"{rrd.name} to load")
    timeline = next((t for r in state.recordings for t in r.timelines if t.name == TIMELINE), None)
    if step is not None:
        if timeline is None:
            names = sorted({t.name for r in state.recordings for t in r.timelines})
            raise InvalidInputError(f"{rrd.name} has no {TIMELINE!r} timeline (it has {names})")
        if not timeline.start <= step <= timeline.end:
            raise InvalidInputError(
                f"step {step} is outside {rrd.name}'s {TIMELINE!r} timeline "
                f"[{timeline.start}, {timeline.end}]"
            )
    elif timeline is not None:
        step = int(timeline.end)
    previous = None
    while True:  # the view list non-empty and the same twice in a row
        views = client.get_state().views
        listed = [(v.view_id, v.view_class, v.name) for v in views]
        if listed and listed == previous:
            break
        previous = listed
        wait("the views")
    if step is None:
        client.set_time(play_state="paused")
    else:
        client.set_time(TIMELINE, sequence=step, play_state="paused")
    frame = None
    while True:  # chunks arrive on demand: wait until two frames in a row are the same
        state = client.get_state()
        shown = client.take_screenshot()
        if shown == frame and not state.loading and _cursor_at(state, step):
            break
        frame = shown
        wait(f"the viewer to show step {step}")
    written = [_save(client, png)]
    if per_view:
        for name, view in _view_files(png, views):
            written.append(_save(client, name, view.view_id))
    return written


def _cursor_at(state, step: int | None) -> bool:
    if step is None:
        return True
    return any(r.current_timeline == TIMELINE and r.current_time == step for r in state.recordings)


def _save(client, path: Path, view_id: str | None = None) -> Path:
    with contextlib.suppress(FileNotFoundError):
        path.unlink()  # so that a PNG from an earlier call never passes for this one
    client.save_screenshot(str(path), view_id=view_id)
    if not path.is_file() or path.stat().st_size == 0:
        raise _ViewerFailed(f"the viewer did not write {path}")
    return path


def _view_files(png: Path, views) -> list[tuple[Path, object]]:
    """``OUT_<view name>.png`` for each view (non-alphanumerics → ``_``; ``_2``… if repeated)."""
    seen: dict[str, int] = {}
    out = []
    for view in views:
        slug = re.sub(r"[^0-9A-Za-z]+", "_", view.name).strip("_") or view.view_class
        seen[slug] = seen.get(slug, 0) + 1
        if seen[slug] > 1:
            slug = f"{slug}_{seen[slug]}"
        out.append((png.with_name(f"{png.stem}_{slug}.png"), view))
    return out


def _stop(proc: subprocess.Popen) -> None:
    """Stop the viewer started here, by its pid: terminate, then kill (bounded waits)."""
    if proc.poll() is not None:
        return
    proc.terminate()
    try:
        proc.wait(_STOP_WAIT_S)
    except subprocess.TimeoutExpired:
        proc.kill()
        with contextlib.suppress(subprocess.TimeoutExpired):
            proc.wait(_STOP_WAIT_S)


def _tail(log: Path) -> str:
    """The last lines of the viewer's log on one line, after its panic message if it has one
    (a panic's message comes first, before a long backtrace)."""
    try:
        text = log.read_text(errors="replace")
    except OSError:
        return "(no log)"
    lines = [" ".join(_ANSI.sub("", ln).split()) for ln in text.splitlines()]
    lines = [ln for ln in lines if ln]
    panic = [ln for ln in lines if "panicked at" in ln][:1]
    tail = [ln for ln in lines[-_LOG_TAIL:] if ln not in panic]
    return " | ".join(panic + (["…"] if panic and tail else []) + tail)[-600:] or "(empty)"


class _OneLineParser(argparse.ArgumentParser):
    """argparse, but a bad command line is one line on stderr (no usage dump), exit 2. (The
    project's scripts share one in their cli module; this tool keeps to the standard library
    and controllers.errors so it can run from any layout of the tree.)"""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {' '.join(str(message).split())} (see --help)\n")


def _seconds(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"expected a finite number of seconds > 0, got {text!r}")
    return value


def main(argv: Sequence[str] | None = None) -> int:
    ap = _OneLineParser(
        prog="python -m scenarios.viewer.screenshot", description=__doc__.splitlines()[0]
    )
    ap.add_argument("rrd", type=Path, help="the recording (.rrd)")
    ap.add_argument("png", type=Path, help="the PNG of the whole viewer")
    ap.add_argument(
        "step", nargs="?", type=int, default=None, help=f"{TIMELINE!r} value (default: the last)"
    )
    ap.add_argument("--per-view", action="store_true", help="also one PNG per view")
    ap.add_argument("--size", default=DEFAULT_SIZE, help=f"window WxH, pixels ({DEFAULT_SIZE})")
    ap.add_argument("--timeout", type=_seconds, default=120.0, help="bound of the waits (s, 120)")
    try:
        args = ap.parse_args(argv)
    except SystemExit as stop:  # argparse: --help (0) or a bad command line (2, one line)
        return int(stop.code or 0)
    try:
        pngs = screenshot(
            args.rrd,
            args.png,
            args.step,
            size=args.size,
            per_view=args.per_view,
            timeout_s=args.timeout,
        )
    except InvalidInputError as exc:
        print(f"{ap.prog}: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    except RenderingUnavailableError as exc:
        print(f"{ap.prog}: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 1
    for p in pngs:
        print(p)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
