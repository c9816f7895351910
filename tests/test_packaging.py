"""The built wheel is usable on its own: its packages import from the wheel, not the checkout,
and the committed assets (paper layout, target texture) ship with it (controllers.assets)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent

#: Run in a fresh interpreter with only the unpacked wheel in front of sys.path; prints JSON.
PROBE = """
import json, sys
import controllers, sim
from controllers.paper import load_paper_layout
from sim.targets import default_texture_path

layout = load_paper_layout()
tex = default_texture_path()
print(json.dumps({
    "controllers": controllers.__file__,
    "sim": sim.__file__,
    "n_points": int(layout.s_star.shape[0]),
    "z_stable": [float(z) for z in layout.stable.z],
    "texture": str(tex),
    "texture_png": tex.read_bytes()[:8] == b"\\x89PNG\\r\\n\\x1a\\n",
}))
"""


def test_wheel_ships_the_assets_and_loads_them_when_installed(tmp_path):
    uv = shutil.which("uv")
    if uv is None:
        pytest.fail("uv is needed to build the wheel (run the tests with `uv run pytest`)")
    dist = tmp_path / "dist"
    subprocess.run(
        [uv, "build", "--wheel", "-o", str(dist), str(REPO)],
        cwd=REPO,
        check=True,
        capture_output=True,
        timeout=120,
    )
    (wheel,) = dist.glob("*.whl")
    site = tmp_path / "site"
    with zipfile.ZipFile(wheel) as zf:
        zf.extractall(site)
    assert not (site / "assets").exists(), "assets must be package data, not a top-level folder"

    work = tmp_path / "elsewhere"  # not the checkout: nothing found relative to the cwd
    work.mkdir()
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(site), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    proc = subprocess.run(
        [sys.executable, "-c", PROBE],
        cwd=work,
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 0, proc.stderr
    got = json.loads(proc.stdout.strip().splitlines()[-1])

    for pkg in ("controllers", "sim"):
        path = Path(got[pkg]).resolve()
        assert path.is_relative_to(site.resolve()), f"{pkg} imported from {path}, not the wheel"
        assert not path.is_relative_to(REPO), path
    assert Path(got["texture"]).resolve().is_relative_to(site.resolve()), got["texture"]
    assert got["texture_png"]
    assert got["n_points"] == 6
    committed = json.loads((REPO / "assets" / "paper_layout.json").read_text())
    assert got["z_stable"] == pytest.approx(committed["cases"]["stable"]["z"])
