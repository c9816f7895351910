"""Run Peter Corke's machinevision-toolbox-python IBVS (the peer) from our environment.

The peer needs full opencv-python, which clashes with our opencv-python-headless, so it runs
in an isolated uv environment::

    uv run --isolated --no-project --with machinevision-toolbox-python==2.4.1 \\
        python scenarios/bench/peers/mvtb_ibvs.py  < request.json  > answer.json

The request and answer formats and the peer's conventions are in ``mvtb_ibvs.py``. The first
call downloads the toolbox and its dependencies into uv's cache (a few hundred MB); later calls
take a few seconds. Only the standard library and numpy are imported here.
"""

import json
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np

MVTB_VERSION = "2.4.1"
SCRIPT = Path(__file__).resolve().parent / "mvtb_ibvs.py"


def _command(uv: str, version: str | None = MVTB_VERSION) -> list[str]:
    pkg = "machinevision-toolbox-python" + (f"=={version}" if version else "")
    return [uv, "run", "--isolated", "--no-project", "--with", pkg, "python", str(SCRIPT)]


def _jsonable(x):
    """numpy arrays and scalars in the request become plain lists and numbers."""
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, np.generic):
        return x.item()
    return x


def run_mvtb(request: dict, timeout_s: float = 600, version: str | None = MVTB_VERSION) -> dict:
    """Run the peer's IBVS on ``request`` (see ``mvtb_ibvs.py``) and return its answer.

    Raises RuntimeError (with the tail of the peer's stderr) when uv is missing, the
    environment cannot be made, the peer fails, times out or answers something not JSON.
    """
    uv = shutil.which("uv")
    if uv is None:
        raise RuntimeError("run_mvtb: the uv executable is not on PATH")
    env = {**os.environ, "MPLBACKEND": "Agg"}
    env.pop("VIRTUAL_ENV", None)
    try:
        proc = subprocess.run(
            _command(uv, version),
            input=json.dumps(_jsonable(request), allow_nan=False),
            capture_output=True,
            text=True,
            timeout=timeout_s,
            env=env,
            cwd=SCRIPT.parent,
        )
    except subprocess.TimeoutExpired as exc:
        raise RuntimeError(f"run_mvtb: the peer took longer than {timeout_s} s") from exc
    tail = "\n".join(proc.stderr.strip().splitlines()[-20:])
    if proc.returncode != 0:
        raise RuntimeError(f"run_mvtb: the peer exited with {proc.returncode}:\n{tail}")
    try:
        return json.loads(proc.stdout)
    except json.JSONDecodeError as exc:
        raise RuntimeError(f"run_mvtb: the peer's answer is not JSON:\n{tail}") from exc


def peer_available(timeout_s: float = 600, version: str | None = MVTB_VERSION) -> bool:
    """True when uv can make the isolated environment and the toolbox imports in it."""
    uv = shutil.which("uv")
    if uv is None:
        return False
    cmd = [*_command(uv, version)[:-1], "-c", "import machinevisiontoolbox, spatialmath"]
    env = {**os.environ, "MPLBACKEND": "Agg"}
    env.pop("VIRTUAL_ENV", None)
    try:
        proc = subprocess.run(cmd, capture_output=True, timeout=timeout_s, env=env)
    except (subprocess.TimeoutExpired, OSError):
        return False
    return proc.returncode == 0
