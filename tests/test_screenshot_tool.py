"""The viewer-screenshot tool (scenarios.viewer.screenshot): a tiny recording shown in the real
Rerun viewer at a given step, the PNGs it writes, the viewer gone afterwards, one-line errors.

The viewer tests need a Vulkan driver (software: ``mesa-vulkan-drivers libvulkan1``) and skip
with the reason without one; the viewer is started once for the module (a few seconds) and once
more for the timeout (stopped at once)."""

from __future__ import annotations

import os
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from matplotlib.image import imread

from controllers.errors import InvalidInputError, RenderingUnavailableError
from scenarios.viewer import screenshot as tool
from scenarios.viewer.screenshot import main, screenshot, vulkan_available

W, H = 800, 600
#: the image is blue for steps 0…4 and orange from step 5 on; the screenshot is at step 3,
#: so orange on screen would mean the cursor stayed at the end (where playback stops)
STEPS, SWITCH, STEP = 10, 5, 3
BLUE, ORANGE = (0, 64, 255), (255, 128, 0)
TIMEOUT_S = 60.0  # bound of every wait for the viewer


def record_tiny(path: Path) -> Path:
    import rerun as rr

    rec = rr.RecordingStream("screenshot_tool_test")
    rec.save(path)
    for k in range(STEPS):
        rec.set_time("step", sequence=k)
        rec.log("plots/value", rr.Scalars([float(k * k)]))
        rec.log(
            "camera/image", rr.Image(np.full((48, 64, 3), BLUE if k < SWITCH else ORANGE, np.uint8))
        )
    rec.flush(timeout_sec=10.0)
    rec.disconnect()
    return path


def fraction_of(img: np.ndarray, rgb: tuple[int, int, int], tol: float = 0.06) -> float:
    """Share of the pixels within ``tol`` (per channel, 0…1) of ``rgb`` (0…255)."""
    near = np.abs(img[..., :3] - np.asarray(rgb) / 255.0) <= tol
    return float(near.all(axis=-1).mean())


@pytest.fixture(scope="module")
def shot(tmp_path_factory):
    ok, why = vulkan_available()
    if not ok:
        pytest.skip(why)
    folder = tmp_path_factory.mktemp("viewer")
    rrd = record_tiny(folder / "tiny.rrd")
    pids: list[int] = []
    t0 = time.monotonic()
    pngs = screenshot(
        rrd,
        folder / "tiny.png",
        STEP,
        size=f"{W}x{H}",
        per_view=True,
        timeout_s=TIMEOUT_S,
        on_start=pids.append,
    )
    return SimpleNamespace(folder=folder, pngs=pngs, pids=pids, seconds=time.monotonic() - t0)


def test_whole_viewer_at_the_step(shot):
    png = shot.pngs[0]
    assert png == shot.folder / "tiny.png" and png.is_file()
    img = imread(png)
    assert img.shape[:2] == (H, W)
    assert float(img[..., :3].var()) > 0
    assert fraction_of(img, BLUE) > 0.05, "the image at step 3 (blue) is not on screen"
    assert fraction_of(img, ORANGE) < 0.001, "the cursor is not at step 3"
    assert (shot.folder / "tiny.log").is_file()
    assert shot.seconds < TIMEOUT_S


def test_one_png_per_view(shot):
    views = {p.name: p for p in shot.pngs[1:]}
    assert set(views) == {"tiny_camera_image.png", "tiny_plots_value.png"}
    image_view = imread(views["tiny_camera_image.png"])
    assert fraction_of(image_view, BLUE) > 0.3
    plot = imread(views["tiny_plots_value.png"])
    assert float(plot[..., :3].var()) > 0


def test_viewer_stopped_afterwards(shot):
    assert len(shot.pids) == 1
    pid = shot.pids[0]
    try:
        import psutil
    except ImportError:
        assert not Path(f"/proc/{pid}").exists(), f"viewer {pid} still running"
    else:
        assert not psutil.pid_exists(pid), f"viewer {pid} still running"
        left = [c.name() for c in psutil.Process().children(recursive=True)]
        assert not [n for n in left if "rerun" in n], left


def test_timeout_is_one_line_and_stops_the_viewer(tmp_path):
    ok, why = vulkan_available()
    if not ok:
        pytest.skip(why)
    rrd = record_tiny(tmp_path / "tiny.rrd")
    pids: list[int] = []
    with pytest.raises(RenderingUnavailableError, match="timed out") as failed:
        screenshot(rrd, tmp_path / "tiny.png", STEP, timeout_s=0.01, on_start=pids.append)
    assert "\n" not in str(failed.value) and "tiny.log" in str(failed.value)
    assert len(pids) == 1 and not Path(f"/proc/{pids[0]}").exists()
    assert not (tmp_path / "tiny.png").exists()


# --- no viewer: bad input and no driver --------------------------------------------------
def test_missing_rrd_is_exit_2_one_line(tmp_path, capsys):
    missing = tmp_path / "nope.rrd"
    assert main([str(missing), str(tmp_path / "out.png"), "3"]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "nope.rrd" in err, err
    assert not list(tmp_path.iterdir())  # nothing started, nothing written


def test_bad_size_and_output_are_invalid_input(tmp_path):
    rrd = tmp_path / "x.rrd"
    rrd.write_bytes(b"")
    with pytest.raises(InvalidInputError, match="WxH"):
        screenshot(rrd, tmp_path / "x.png", 0, size="800")
    with pytest.raises(InvalidInputError, match=r"\.png"):
        screenshot(rrd, tmp_path / "x.jpg", 0)
    assert main([str(rrd), str(tmp_path / "x.png"), "--size", "big"]) == 2


def test_no_vulkan_driver_is_exit_1(tmp_path, capsys, monkeypatch):
    rrd = tmp_path / "x.rrd"
    rrd.write_bytes(b"")
    monkeypatch.setattr(tool, "vulkan_available", lambda: (False, "no Vulkan driver (test)"))
    assert main([str(rrd), str(tmp_path / "x.png")]) == 1
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "no Vulkan driver (test)" in err, err


def test_vulkan_check_reports_why(monkeypatch, tmp_path):
    monkeypatch.setenv("VK_DRIVER_FILES", os.fspath(tmp_path / "none.json"))
    ok, why = vulkan_available()
    assert not ok and "mesa-vulkan-drivers libvulkan1" in why
