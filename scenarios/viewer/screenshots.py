"""Screenshots of the real Rerun viewer (native, headless, software Vulkan, 127.0.0.1 only).

Runs ``paper_unstable`` (the Panda, rendered features) and the paper's unstable case on the
free-flying camera (noise-free), records both through the project's one recorder, and saves
PNGs of the whole viewer: the Panda run at its closest approach, when it leaves the goal and
at the end; the free camera when it leaves the goal. The steps come from the runs' own events
(scenarios.recording.run_events). The screenshot tool is
``../shared/tools/rrd_screenshot.py``
(beside the project; ``--tool`` to point elsewhere); it needs ``mesa-vulkan-drivers
libvulkan1``. A small copy of the "leaving" screenshot goes to ``docs/`` (``--docs``).

    uv run scenarios/screenshots.py --out out/screenshots --docs
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np

from controllers.errors import RenderingUnavailableError
from scenarios.core.cli import OneLineParser, out_dir
from scenarios.core.paths import ROOT

TOOL = ROOT.parent / "shared" / "tools" / "rrd_screenshot.py"
DOCS_PNG = ROOT / "docs" / "paper_unstable_viewer.png"
SIZE = "1400x900"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def screenshot(tool: Path, rrd: Path, png: Path, step: int, timeout: float = 180.0) -> Path:
    """One PNG of the viewer showing ``rrd`` with the time cursor at ``step``."""
    env = dict(os.environ, RR_PORT=str(_free_port()), RR_SIZE=SIZE)
    cmd = [sys.executable, str(tool), str(rrd), str(png), str(int(step))]
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=timeout)
    if done.returncode != 0 or not png.is_file():
        tail = (done.stdout + done.stderr).strip().splitlines()[-3:]
        raise RenderingUnavailableError(
            f"screenshot of {rrd} at step {step} failed: {' | '.join(tail)}"
        )
    return png


def _steps(result) -> dict[str, int]:
    """closest approach, leaving the goal and the end, from the run's own events."""
    from scenarios.recording import run_end, run_events

    tr = result.trace
    events = run_events(
        tr.feature_error_px, np.linalg.norm(tr.translation_error, axis=1), run_end(result)
    )
    steps = {"end": tr.iterations - 1}
    for ev in events:
        if ev.text.startswith("closest approach"):
            steps["closest"] = ev.step
        elif ev.text.startswith("left the goal"):
            steps["leaving"] = ev.step
    return steps


def panda_run(out: Path):
    from scenarios.core.runner import RunOptions, run
    from scenarios.core.scenario_file import load_case

    return run(load_case("paper_unstable"), RunOptions(out=out, record=True, quiet=True))


def free_camera_run(out: Path):
    from controllers.paper import load_paper_layout
    from scenarios.paper import common as pc
    from scenarios.paper.free_camera import simulate

    sc = pc.scene(load_paper_layout(), "unstable")
    run = simulate(sc, pc.initial_camera_pose(), pc.config(0.0, 0))
    return run, pc.log_run_rrd(run, out / "free_unstable_clean.rrd", "free_unstable_clean", sc)


def small_copy(png: Path, dest: Path, width: int = 1100) -> Path:
    """A reduced copy (≤ ~300 KB: resized, 256-colour palette) for docs/."""
    from PIL import Image

    im = Image.open(png).convert("RGB")
    im = im.resize((width, round(im.height * width / im.width)), Image.LANCZOS)
    im.quantize(colors=256, method=Image.Quantize.FASTOCTREE).save(dest, optimize=True)
    return dest


def take_all(out: Path, tool: Path, docs: bool) -> list[Path]:
    """Run both scenarios, take the screenshots (module docstring); the PNGs written."""
    from scenarios.core.progress import progress

    bar = progress(total=6, desc="screenshots", unit="step")
    res = panda_run(out)
    bar.update()
    steps, pngs = _steps(res.result), []
    for name in ("closest", "leaving", "end"):
        if name in steps:
            pngs.append(
                screenshot(tool, res.rrd_path, out / f"paper_unstable_{name}.png", steps[name])
            )
            print(
                f"paper_unstable ({res.outcome.value} at {res.outcome_iteration}): {name} = "
                f"step {steps[name]} → {pngs[-1]}"
            )
        bar.update()
    free, rrd = free_camera_run(out)
    bar.update()
    fsteps = _steps(free.result)
    step = fsteps.get("leaving", fsteps["end"])
    pngs.append(screenshot(tool, rrd, out / "free_unstable_clean_leaving.png", step))
    bar.update()
    bar.close()
    print(
        f"free camera ({free.outcome.value} at {free.outcome_iteration}): step {step} → {pngs[-1]}"
    )
    if docs and "leaving" in steps:
        dest = small_copy(out / "paper_unstable_leaving.png", DOCS_PNG)
        print(f"wrote {dest.relative_to(ROOT)} ({dest.stat().st_size / 1e3:.0f} KB)")
        pngs.append(dest)
    return pngs


def main(argv: list[str] | None = None) -> int:
    ap = OneLineParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=out_dir, default=Path("out/screenshots"))
    ap.add_argument("--tool", type=Path, default=TOOL, help="rrd_screenshot.py")
    ap.add_argument("--docs", action="store_true", help=f"write {DOCS_PNG.relative_to(ROOT)}")
    args = ap.parse_args(argv)
    if not args.tool.is_file():
        ap.error(f"--tool {args.tool}: no such file (the shared rrd_screenshot.py)")
    args.out.mkdir(parents=True, exist_ok=True)
    try:
        take_all(args.out, args.tool, args.docs)
    except (RenderingUnavailableError, subprocess.TimeoutExpired) as exc:
        print(f"{ap.prog}: error: {exc}", file=sys.stderr)
        return 1
    return 0
