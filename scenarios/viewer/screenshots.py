"""Screenshots of the real Rerun viewer (native, headless, software Vulkan, 127.0.0.1 only).

Runs ``paper_unstable`` (the Panda, rendered features), the paper's unstable case on the
free-flying camera (noise-free) and ``rescue_offline`` (certify-then-servo, rendered), records
each through the project's one recorder, and saves PNGs of the whole viewer: the Panda run at
its closest approach, when it leaves the goal and at the end; the free camera when it leaves
the goal; the rescue when its estimate is certified and after the servo. The steps come from
the runs' own events (scenarios.recording.run_events) and the exploration. The screenshot tool
is the project's own (:mod:`scenarios.viewer.screenshot`; software Vulkan from Debian's
``mesa-vulkan-drivers libvulkan1``). ``--docs`` writes small copies to ``docs/``.

    uv run scenarios/screenshots.py --out out/screenshots --docs
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from controllers.errors import RenderingUnavailableError
from scenarios.core.cli import OneLineParser, out_dir
from scenarios.core.paths import DOCS, ROOT
from scenarios.viewer.screenshot import screenshot as viewer_screenshot

DOCS_PNG = DOCS / "paper_unstable_viewer.png"
RESCUE_PNGS = {
    "certified": DOCS / "rescue_offline_certified.png",
    "servoed": DOCS / "rescue_offline_servoed.png",
}
SIZE = "1400x900"


def screenshot(rrd: Path, png: Path, step: int) -> Path:
    """One PNG of the whole viewer showing ``rrd`` with the time cursor at ``step``."""
    return viewer_screenshot(rrd, png, int(step), size=SIZE)[0]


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
    """The paper's unstable case on the free-flying camera (free_paper_unstable.toml), noise-free,
    recorded by the runner as ``free_unstable_clean``: (the run, its .rrd)."""
    from dataclasses import replace

    from scenarios.core.runner import RunOptions, run
    from scenarios.core.scenario_file import load_case

    scn = replace(load_case("free_paper_unstable"), name="free_unstable_clean")
    res = run(scn, RunOptions(out=out, record=True, quiet=True))
    return res, res.rrd_path


def rescue_run(out: Path):
    from scenarios.core.runner import RunOptions, run
    from scenarios.core.scenario_file import load_case

    return run(load_case("rescue_offline"), RunOptions(out=out, record=True, quiet=True))


def rescue_steps(res) -> dict[str, int]:
    """The step at which the estimate was certified and the last step of the servo (the
    servo's steps follow the exploration's on the recording's ``step`` timeline)."""
    ex = res.exploration
    steps = {"certified": ex.certified_view if ex.certified else ex.steps - 1}
    steps["servoed"] = ex.steps + max(res.iterations - 1, 0)
    return steps


def small_copy(png: Path, dest: Path, width: int = 1100) -> Path:
    """A reduced copy (≤ ~300 KB: resized, 256-colour palette) for docs/."""
    from PIL import Image

    im = Image.open(png).convert("RGB")
    im = im.resize((width, round(im.height * width / im.width)), Image.LANCZOS)
    im.quantize(colors=256, method=Image.Quantize.FASTOCTREE).save(dest, optimize=True)
    return dest


def take_all(out: Path, docs: bool) -> list[Path]:
    """Run the scenarios, take the screenshots (module docstring); the PNGs written."""
    from scenarios.core.progress import progress

    bar = progress(total=9, desc="screenshots", unit="step")
    res = panda_run(out)
    bar.update()
    steps, pngs = _steps(res.result), []
    for name in ("closest", "leaving", "end"):
        if name in steps:
            pngs.append(screenshot(res.rrd_path, out / f"paper_unstable_{name}.png", steps[name]))
            print(
                f"paper_unstable ({res.outcome.value} at {res.outcome_iteration}): {name} = "
                f"step {steps[name]} → {pngs[-1]}"
            )
        bar.update()
    free, rrd = free_camera_run(out)
    bar.update()
    fsteps = _steps(free.result)
    step = fsteps.get("leaving", fsteps["end"])
    pngs.append(screenshot(rrd, out / "free_unstable_clean_leaving.png", step))
    bar.update()
    print(
        f"free camera ({free.outcome.value} at {free.outcome_iteration}): step {step} → {pngs[-1]}"
    )
    rescue = rescue_run(out)
    bar.update()
    for name, step in rescue_steps(rescue).items():
        pngs.append(screenshot(rescue.rrd_path, out / f"rescue_offline_{name}.png", step))
        print(f"rescue_offline ({rescue.outcome.value}): {name} = step {step} → {pngs[-1]}")
        if docs:
            dest = small_copy(pngs[-1], RESCUE_PNGS[name])
            print(f"wrote {dest.relative_to(ROOT)} ({dest.stat().st_size / 1e3:.0f} KB)")
            pngs.append(dest)
        bar.update()
    bar.close()
    if docs and "leaving" in steps:
        dest = small_copy(out / "paper_unstable_leaving.png", DOCS_PNG)
        print(f"wrote {dest.relative_to(ROOT)} ({dest.stat().st_size / 1e3:.0f} KB)")
        pngs.append(dest)
    return pngs


def main(argv: list[str] | None = None) -> int:
    ap = OneLineParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=out_dir, default=Path("out/screenshots"))
    ap.add_argument("--docs", action="store_true", help="write the small copies in docs/")
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    try:
        take_all(args.out, args.docs)
    except RenderingUnavailableError as exc:
        print(f"{ap.prog}: error: {exc}", file=sys.stderr)
        return 1
    return 0
