"""Work and memory bounded by what a run needs, not by its length or its input's size.

1. The servo loop's trace keeps the small per-step arrays of the :class:`Trace`, never a step's
   record, frame or wrist image: a rendered run's peak memory does not grow with its steps.
2. The dot-overlap check of :mod:`sim.targets` is O(n log n) (a grid hash), not O(n²): a
   20 000-point target is answered in well under a second, in a few MB.
3. A scenario file must be a regular file of at most 1 MiB, checked before it is read:
   /dev/zero, a FIFO and a huge file are one line and exit status 2, never a hang.
4. Extreme values of a scenario file are refused by range, with their unit, in one line: the
   control period, the start offset, the desired eye and pitch, a model's own refusal (a
   constant depth of 1e300 m), a 5000-deep array, a 240-character name.

The runs that must not be able to take the machine down with them (the old code read /dev/zero
until MemoryError and spent 19 GB on a 20 000-point target) run in a subprocess with a
bounded address space and a timeout.
"""

from __future__ import annotations

import dataclasses
import gc
import json
import os
import resource
import subprocess
import sys
import time
import weakref
from pathlib import Path

import numpy as np
import pytest

from controllers.camera import Intrinsics
from controllers.depth import ExactDepth
from controllers.errors import ConfigurationError, InvalidInputError
from controllers.ibvs import LawConfig
from controllers.lie import offset_pose, so3_log_batch
from controllers.outcome import OutcomeCriteria, OutcomeRule
from controllers.sensors import IdealSensor
from controllers.servo import Trace, run_servo
from scenarios.core import scenario_file
from scenarios.core.scenario_file import load_scenario
from sim.free_camera import FreeCamera
from sim.targets import Target, TargetStyle, planar_dot_target

REPO = Path(__file__).resolve().parent.parent
K = Intrinsics.from_fovy(60.0, 640, 480)
SQUARE = np.array([[-0.1, -0.1, 1.0], [0.1, -0.1, 1.0], [0.1, 0.1, 1.0], [-0.1, 0.1, 1.0]])
GIB = 1 << 30
MAX_FILE_BYTES = 1 << 20  # scenario_file.MAX_FILE_BYTES, the documented cap (1 MiB)
MAX_NAME_LENGTH = 100  # scenario_file.MAX_NAME_LENGTH


def limited(address_space: int = 4 * GIB):
    """A ``preexec_fn`` bounding the child's address space (a runaway allocation fails fast)."""

    def apply() -> None:
        resource.setrlimit(resource.RLIMIT_AS, (address_space, address_space))

    return apply


def one_line_refusal(proc: subprocess.CompletedProcess) -> str:
    """The single stderr line of a run refused with exit status 2 (and nothing on stdout)."""
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2, (proc.returncode, proc.stdout[-2000:], proc.stderr[-2000:])
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr[-2000:]
    assert proc.stdout == ""
    return lines[0]


def run_py(*args, timeout: float = 60, **kw) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "scenarios/run.py", *map(str, args)],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=timeout,
        **kw,
    )


# --- 1. the trace keeps no frame and no image --------------------------------------------------
class ImageRig:
    """A free camera whose every frame carries a 640×480 RGB image, as a rendering rig's does;
    it keeps a weak reference to each image (to see which ones outlive the run)."""

    def __init__(self, inner: FreeCamera) -> None:
        self.inner, self.images = inner, []
        self.intrinsics, self.width, self.height = inner.intrinsics, inner.width, inner.height
        self.control_period = inner.control_period

    def _seen(self, frame):
        image = np.zeros((self.height, self.width, 3), np.uint8)
        self.images.append(weakref.ref(image))
        return dataclasses.replace(frame, image=image)

    def reset(self, T, image):
        return self._seen(self.inner.reset(T, image))

    def plan(self, frame, twist):
        return self.inner.plan(frame, twist)

    def advance(self, command, image):
        return self._seen(self.inner.advance(command, image))

    def close(self) -> None:
        self.inner.close()


class KeepEverything:
    """An observer that keeps every record: the trace the old builder built from them."""

    def __init__(self) -> None:
        self.rows = []

    def start(self, setup) -> None:
        self.p_star = setup.p_star

    def step(self, record) -> None:
        self.rows.append(record)

    def end(self, result) -> None:
        pass


def free_run(steps: int, observers=(), rig=None):
    rig = rig or FreeCamera(SQUARE, K, 640, 480, 0.05, "exp")
    T0 = offset_pose(np.eye(4), np.array([0.03, -0.02, 0.05]), np.radians([3.0, -2.0, 20.0]))
    rule = OutcomeRule(OutcomeCriteria(max_iterations=steps), hold_to_end=True)
    law = LawConfig("mean", 1.0)
    res = run_servo(rig, IdealSensor(), ExactDepth(), law, rule, np.eye(4), T0, observers=observers)
    assert res.iterations == steps, (res.outcome, res.reason)
    return res


class CountImages:
    """An observer that counts, as the run ends (the loop still running its ``end``), the
    images of the rig's frames still alive."""

    def __init__(self, rig: ImageRig) -> None:
        self.rig, self.alive = rig, None

    def start(self, setup) -> None:
        pass

    def step(self, record) -> None:
        pass

    def end(self, result) -> None:
        gc.collect()
        self.alive = sum(ref() is not None for ref in self.rig.images)


def test_the_loop_keeps_no_frame_and_no_image():
    """Every frame of a 300-step run carries a 0.9 MB image: as the run ends, at most the
    last two are alive (301 frames: the teaching one, the start and one per step but the last,
    which ends the run at the cap).
    (Before: the trace builder kept every StepRecord, hence every frame and its image: 301
    of 302 alive, 277 MB, until the run returned.)"""
    rig = ImageRig(FreeCamera(SQUARE, K, 640, 480, 0.05, "exp"))
    count = CountImages(rig)
    res = free_run(300, observers=(count,), rig=rig)
    assert len(rig.images) == 301 and count.alive <= 2, count.alive
    assert res.trace.iterations == 300


def test_the_trace_is_the_one_built_from_every_record():
    """The trace (now kept as small per-step arrays) is bit for bit the one stacked from the
    records (the way it was built before), field by field (a control: this held before)."""
    keep = KeepEverything()
    tr = free_run(250, observers=(keep,)).trace
    rows, n = keep.rows, len(SQUARE)

    def stack(get, *shape):
        return np.array([get(r) for r in rows], dtype=float).reshape(len(rows), *shape)

    expected = {
        "time": stack(lambda r: r.frame.time),
        "feature_error_px": stack(lambda r: r.sample.feature_error_px),
        "measured_error_px": stack(
            lambda r: float(np.linalg.norm(r.measurement.pixels - keep.p_star))
        ),
        "translation_error": stack(lambda r: r.translation_error, 3),
        "rotation_error": so3_log_batch(stack(lambda r: r.R_error, 3, 3)),
        "twist": stack(lambda r: r.twist, 6),
        "achieved_twist": stack(lambda r: r.rig.achieved, 6),
        "actuation": stack(lambda r: np.zeros(0), 0),
        "q": stack(lambda r: np.zeros(0), 0),
        "task_error": stack(lambda r: r.command.e, 6),
        "z_hat": stack(lambda r: r.z_hat, n),
        "depths": stack(lambda r: r.frame.depths, n),
        "pixels": stack(lambda r: r.measurement.pixels, n, 2),
    }
    assert {f.name for f in dataclasses.fields(Trace)} == set(expected)
    for name, want in expected.items():
        got = getattr(tr, name)
        assert got.dtype == want.dtype and got.shape == want.shape, name
        assert got.tobytes() == want.tobytes(), name
        assert not got.flags.writeable, name


PEAK = """
import json, resource, sys
from scenarios.core.run_files import main
code = main(sys.argv[1:])
peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
print(json.dumps({"code": code, "peak_kib": peak}))
"""


@pytest.mark.render
def test_rendered_run_peak_memory_does_not_grow_with_its_steps(tmp_path):
    """paper_stable (rendered, --no-record, with hold_to_end so that it runs every step) for 40
    and for 400 steps, in parallel subprocesses: the 10× longer run's peak RSS
    is within 20 % of the short one's. Before the fix, 0.9 MB a step: 40 → 414 MB, 400 →
    731 MB (and 150 → 523 MB, 1500 → 1747 MB); after: 391 MB for each of the four. 40/400
    rather than 150/1500 to keep the suite quick (1500 rendered steps take 40–65 s here)."""
    case = tmp_path / "paper_stable.toml"
    text = (REPO / "scenarios/cases/paper_stable.toml").read_text()
    case.write_text(text.replace("[criteria]", "[criteria]\nhold_to_end = true", 1))
    procs = {
        n: subprocess.Popen(
            [
                sys.executable,
                "-c",
                PEAK,
                str(case),
                "--no-record",
                "--steps",
                str(n),
                "--out",
                str(tmp_path / str(n)),
            ],
            cwd=REPO,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for n in (40, 400)
    }
    peak = {}
    for n, proc in procs.items():
        out, err = proc.communicate(timeout=600)
        assert proc.returncode == 0, err[-3000:]
        last = json.loads(out.strip().splitlines()[-1])
        assert last["code"] == 0, out[-3000:]
        summary = json.loads((tmp_path / str(n) / "paper_stable.json").read_text())
        assert summary["iterations"] == n, summary["reason"]
        peak[n] = last["peak_kib"] / 1024
    assert peak[400] <= 1.2 * peak[40], peak


# --- 2. the overlap check is O(n log n) ---------------------------------------------------------
def overlaps_reference(points: np.ndarray, radii: np.ndarray) -> bool:
    """The O(n²) definition: two dots closer than 2·(r_i + r_j)."""
    d = np.linalg.norm(points[:, None, :2] - points[None, :, :2], axis=-1)
    d += np.eye(len(points)) * 1e9
    return bool(np.any(d < 2.0 * (radii[:, None] + radii[None, :])))


def make_target(points: np.ndarray, radii: np.ndarray, plate: float) -> Target:
    return Target("t", points, radii, TargetStyle.POSTS, (plate, plate))


@pytest.mark.parametrize("seed", range(40))
def test_overlap_check_agrees_with_its_definition(seed):
    """Random layouts, uniform and mixed radii (1 : 20), near the threshold: refused exactly
    when two dots are closer than 2·(r_i + r_j)."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 120))
    r = np.full(n, 0.01) if seed % 2 else rng.uniform(0.002, 0.04, n)
    spread = rng.uniform(0.1, 2.0)
    xy = rng.uniform(-spread, spread, (n, 2))
    P = np.c_[xy, rng.uniform(0, 0.1, n)]
    plate = 2 * (spread + 0.2)
    if overlaps_reference(P, r):
        with pytest.raises(InvalidInputError, match="overlap"):
            make_target(P, r, plate)
    else:
        assert make_target(P, r, plate).n_points == n


@pytest.mark.parametrize("seed", range(12))
def test_overlap_check_agrees_at_the_threshold_far_from_the_origin(seed):
    """Pairs at 2·(r_i + r_j)·(1 + δ), δ in ±1e-9 and 0, in random directions, 1 m to 10 km
    from the origin, equal and mixed radii: the same verdict as the definition's."""
    rng = np.random.default_rng(100 + seed)
    n = 60
    r = np.full(n, 0.01) if seed % 2 else rng.uniform(0.005, 0.05, n)
    xy = np.zeros((n, 2))
    xy[0::2] = rng.uniform(-1.0, 1.0, (n // 2, 2)) * 40.0  # spread: few accidental pairs
    angle = rng.uniform(0, 2 * np.pi, n // 2)
    delta = rng.choice([-1e-9, 0.0, 1e-9], n // 2)
    gap = 2.0 * (r[0::2] + r[1::2]) * (1.0 + delta)
    xy[1::2] = xy[0::2] + gap[:, None] * np.c_[np.cos(angle), np.sin(angle)]
    xy += 10.0 ** rng.uniform(0, 4) * rng.choice([-1.0, 1.0], 2)
    P = np.c_[xy - xy.mean(axis=0), np.zeros(n)]
    plate = 2 * (np.abs(P[:, :2]).max() + 0.2)
    layouts = [slice(None)] + [[2 * p, 2 * p + 1] for p in range(n // 2)]  # all; each pair
    verdicts = []
    for keep in layouts:
        refused = overlaps_reference(P[keep], r[keep])
        try:
            make_target(P[keep], r[keep], plate)
            assert not refused, keep
        except InvalidInputError as exc:
            assert refused and "overlap" in str(exc), keep
        verdicts.append(refused)
    assert any(verdicts[1:]) and not all(verdicts[1:])  # both sides of the threshold


def test_overlap_check_at_the_threshold():
    r = np.full(2, 0.01)
    exactly = np.array([[0.0, 0.0, 0.0], [0.04, 0.0, 0.0]])  # 2·(r + r) apart: allowed
    assert make_target(exactly, r, 1.0).n_points == 2
    closer = exactly * [[1.0, 1.0, 1.0], [0.999, 1.0, 1.0]]
    with pytest.raises(InvalidInputError, match="overlap"):
        make_target(closer, r, 1.0)
    same = np.zeros((3, 3))
    with pytest.raises(InvalidInputError, match="overlap"):
        make_target(same, np.full(3, 0.01), 1.0)


BIG_TARGETS = """
import json, sys, time, tracemalloc
import numpy as np
from controllers.errors import InvalidInputError
from sim.targets import planar_dot_target

out = {}
rng = np.random.default_rng(0)
side = 141
g = (np.arange(side * side) % side, np.arange(side * side) // side)
grid = (np.c_[g[0], g[1]] - side / 2) * 0.05  # 19 881 dots 5 cm apart, r = 1 cm: valid
layouts = {
    "random": rng.uniform(-3.0, 3.0, (20000, 2)),  # 20 000 random dots: they overlap
    "grid": grid,
    "one_spot": np.zeros((20000, 2)),  # 20 000 coincident dots
}
for name, xy in layouts.items():
    tracemalloc.start()
    t0 = time.perf_counter()
    try:
        planar_dot_target(xy, radius=0.01, plate_size=(8.0, 8.0))
        result = "ok"
    except InvalidInputError as exc:
        result = str(exc)
    out[name] = dict(result=result, seconds=time.perf_counter() - t0,
                     peak_mb=tracemalloc.get_traced_memory()[1] / 2**20)
    tracemalloc.stop()
print(json.dumps(out))
"""


def test_20000_point_targets_are_answered_in_a_second_and_a_few_mb():
    """20 000 random dots (they overlap: one line), a valid 141×141 grid (accepted) and 20 000
    coincident dots: each under a second and 64 MB of numpy allocations (tracemalloc), in a
    subprocess bounded to 4 GiB. (Before: the n×n distance matrix, 19 GB and 75 s for one.)"""
    proc = subprocess.run(
        [sys.executable, "-c", BIG_TARGETS],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=120,
        preexec_fn=limited(),
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    out = json.loads(proc.stdout)
    assert out["grid"]["result"] == "ok"
    for name in ("random", "one_spot"):
        assert "overlap" in out[name]["result"] and "\n" not in out[name]["result"]
    for name, r in out.items():
        assert r["seconds"] < 1.0 and r["peak_mb"] < 64, (name, r)


def test_a_20000_point_file_is_one_line_in_seconds(tmp_path):
    """A posts file of 20 000 points (under the size cap) whose dots overlap: exit 2 and one
    line from scenarios/run.py within a few seconds, in a 4 GiB address space."""
    rng = np.random.default_rng(1)
    P = np.c_[rng.uniform(-0.5, 0.5, (20000, 2)), rng.uniform(0.8, 1.0, 20000)]
    rows = ", ".join(f"[{x:.4f}, {y:.4f}, {z:.4f}]" for x, y, z in P)
    path = tmp_path / "many.toml"
    path.write_text(
        f'name = "many"\nworld = "free_camera"\n[target]\nkind = "posts"\n'
        f'points_camera_m = [{rows}]\n[depth]\nmodel = "exact"\n'
    )
    assert path.stat().st_size < MAX_FILE_BYTES
    t0 = time.perf_counter()
    proc = run_py(path, "--no-record", "--out", tmp_path / "out", preexec_fn=limited())
    line = one_line_refusal(proc)
    assert "overlap" in line and time.perf_counter() - t0 < 20, line
    assert not (tmp_path / "out").exists()


def test_planar_targets_keep_their_checks():
    """The default and the committed layouts still pass; the other checks still refuse."""
    assert planar_dot_target().n_points == 6
    with pytest.raises(InvalidInputError, match="inside the plate"):
        planar_dot_target(np.array([[0.0, 0.0], [0.5, 0.0], [0.0, 0.1]]))


# --- 3. scenario files are regular files of at most 1 MiB ----------------------------------------
def test_dev_zero_is_one_line_not_a_memory_error(tmp_path):
    """(Before: read until MemoryError, a traceback — here in a 4 GiB address space.)"""
    proc = run_py("/dev/zero", "--out", tmp_path / "out", timeout=60, preexec_fn=limited())
    line = one_line_refusal(proc)
    assert "/dev/zero: not a regular file (a character device)" in line, line
    with pytest.raises(ConfigurationError, match="not a regular file"):
        load_scenario("/dev/zero")


def test_a_fifo_is_one_line_not_a_hang(tmp_path):
    """A FIFO with no writer (before: blocked forever in open; here: a 60 s timeout)."""
    fifo = tmp_path / "pipe.toml"
    os.mkfifo(fifo)
    try:
        proc = run_py(fifo, "--out", tmp_path / "out", timeout=60)
    except subprocess.TimeoutExpired:
        pytest.fail("scenarios/run.py blocked on a FIFO")
    line = one_line_refusal(proc)
    assert f"{fifo}: not a regular file (a FIFO)" in line, line
    with pytest.raises(ConfigurationError, match="not a regular file"):
        load_scenario(fifo)
    assert not (tmp_path / "out").exists()


def test_a_directory_is_one_line(tmp_path):
    with pytest.raises(ConfigurationError, match=r"not a regular file \(a directory\)"):
        load_scenario(tmp_path)


def test_the_caps_are_the_documented_ones():
    assert (scenario_file.MAX_FILE_BYTES, scenario_file.MAX_NAME_LENGTH) == (1 << 20, 100)


def sparse_file(path: Path, size: int) -> Path:
    with path.open("wb") as f:
        f.truncate(size)  # no disk used
    return path


def size_message(path: Path, size: int) -> str:
    return f"{path}: {size} bytes: a scenario file is at most {MAX_FILE_BYTES} bytes (1 MiB)"


def test_a_file_over_the_size_cap_is_refused_by_its_size(tmp_path):
    """One byte over 1 MiB (before: read, then a TOML syntax error)."""
    path = sparse_file(tmp_path / "big.toml", MAX_FILE_BYTES + 1)
    with pytest.raises(ConfigurationError) as exc:
        load_scenario(path)
    assert str(exc.value) == size_message(path, MAX_FILE_BYTES + 1)
    line = one_line_refusal(run_py(path, "--out", tmp_path / "out"))
    assert line.endswith(size_message(path, MAX_FILE_BYTES + 1)), line
    assert not (tmp_path / "out").exists()


def test_an_8_gib_file_is_refused_before_it_is_read(tmp_path):
    """A sparse 8 GiB file, in a 4 GiB address space: refused by its size within seconds
    (before: read whole, a MemoryError here)."""
    path = sparse_file(tmp_path / "huge.toml", 8 * GIB)
    t0 = time.perf_counter()
    line = one_line_refusal(run_py(path, "--out", tmp_path / "out", preexec_fn=limited()))
    assert line.endswith(size_message(path, 8 * GIB)), line
    assert time.perf_counter() - t0 < 30


def test_a_file_at_the_size_cap_is_read(tmp_path):
    """Exactly 1 MiB (padding in a comment) is still a scenario file."""
    text = 'name = "cap"\nworld = "free_camera"\n[target]\nkind = "paper"\ncase = "stable"\n'
    text += '[depth]\nmodel = "paper"\n#'
    path = tmp_path / "cap.toml"
    path.write_text(text + "x" * (MAX_FILE_BYTES - len(text) - 1) + "\n")
    assert path.stat().st_size == MAX_FILE_BYTES
    assert load_scenario(path).name == "cap"


# --- 4. extreme values: one line, with the unit -------------------------------------------------
BASE = """name = "extreme"
world = "panda"
[target]
kind = "paper"
case = "stable"
[depth]
model = "paper"
"""

EXTREME = {
    "control_period": (
        BASE.replace('world = "panda"', 'world = "panda"\ncontrol_period_s = 1e300'),
        "control_period_s = 1e+300: expected a number in [0.001, 1] (s)",
    ),
    "tiny_control_period": (  # before: a Panda run of 0 physics steps a period
        BASE.replace('world = "panda"', 'world = "panda"\ncontrol_period_s = 1e-300'),
        "control_period_s = 1e-300: expected a number in [0.001, 1] (s)",
    ),
    "rotation": (
        BASE + "[start]\nrotation_deg = [1e300, 0, 0]\n",
        "start.rotation_deg = [1e+300, 0, 0]: expected a list of 3 numbers in [-180, 180] (degrees",
    ),
    "translation": (
        BASE + "[start]\ntranslation_mm = [1e300, 0, 0]\n",
        "start.translation_mm = [1e+300, 0, 0]: expected a list of 3 numbers in [-2000, 2000] (mm",
    ),
    "eye": (
        BASE + "[desired]\neye_m = [1e300, 0, 0]\n",
        "desired.eye_m = [1e+300, 0, 0]: expected a list of 3 numbers in [-10, 10] (m",
    ),
    "pitch": (
        BASE + "[desired]\npitch_deg = 90\n",
        "desired.pitch_deg = 90: expected a number in (-90, 90) (degrees",
    ),
    "constant_depth": (
        BASE.replace('model = "paper"', 'model = "constant"\nvalue_m = 1e300'),
        "constant depth = 1e+300 m is outside [1e-09, 1e+09] m",
    ),
    "deep_array": (
        BASE.replace('kind = "paper"', "kind = " + "[" * 5000 + "]" * 5000),
        "TOML nested too deeply",
    ),
    "long_name": (
        BASE.replace('"extreme"', '"' + "n" * 240 + '"'),
        f"expected a non-empty file-name stem of at most {MAX_NAME_LENGTH} characters",
    ),
}


def write_extreme(tmp_path: Path, key: str) -> Path:
    path = tmp_path / f"{key}.toml"
    path.write_text(EXTREME[key][0])
    return path


@pytest.mark.parametrize("key", sorted(EXTREME))
def test_extreme_value_is_one_configuration_error(key, tmp_path):
    path = write_extreme(tmp_path, key)
    with pytest.raises(ConfigurationError) as exc:
        load_scenario(path)
    msg = str(exc.value)
    assert msg.startswith(f"{path}: ") and "\n" not in msg and len(msg) < 400, msg
    assert EXTREME[key][1] in msg, msg


CLI = ["--ideal-features", "--steps", "3", "--no-record"]


def test_extreme_values_through_the_front_door_are_one_line_and_write_nothing(tmp_path, capsys):
    """The front door's main (scenarios/run.py's) on each file: exit 2, one line on stderr,
    no output folder. (Before: 1e300 s ran a run and wrote its JSON, 1e300 mm failed only after
    the run had been written, 1e300° and 1e300 m were tracebacks, the deep array a
    RecursionError, the constant depth an IllConditionedError, the long name an OSError from
    the lock file's name.)"""
    from scenarios.core.run_files import main

    for key in EXTREME:
        assert main([str(write_extreme(tmp_path, key)), *CLI, "--out", str(tmp_path / "out")]) == 2
        captured = capsys.readouterr()
        lines = captured.err.strip().splitlines()
        assert len(lines) == 1 and EXTREME[key][1] in lines[0], (key, captured.err)
        assert captured.out == ""
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("key", ["control_period", "translation", "long_name"])
def test_extreme_values_at_the_command_line_are_one_line_and_write_nothing(key, tmp_path):
    """scenarios/run.py in a subprocess, for the three that used to write or half-write their
    outputs (a run at 1e300 s, an IK failure written after the run, the lock's OSError)."""
    line = one_line_refusal(run_py(write_extreme(tmp_path, key), *CLI, "--out", tmp_path / "out"))
    assert EXTREME[key][1] in line, line
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    "text",
    [
        BASE.replace('world = "panda"', 'world = "panda"\ncontrol_period_s = 1.0'),
        BASE.replace('world = "panda"', 'world = "free_camera"\ncontrol_period_s = 0.001'),
        BASE + "[start]\nrotation_deg = [180, -180, 0]\ntranslation_mm = [2000, -2000, 0]\n",
        BASE + "[desired]\neye_m = [0.6, 0.0, 0.75]\npitch_deg = 89.0\n",
        BASE.replace('"extreme"', '"' + "n" * 100 + '"'),
    ],
)
def test_values_at_the_bounds_are_accepted(text, tmp_path):
    path = tmp_path / "ok.toml"
    path.write_text(text)
    assert load_scenario(path).name.startswith(("extreme", "n"))


def test_long_values_are_shortened_in_the_message(tmp_path):
    """A key's value is shown in the message, cut to a readable length (one short line)."""
    path = tmp_path / "long.toml"
    path.write_text(BASE + "[start]\ntranslation_mm = [" + ", ".join(["1.0"] * 5000) + "]\n")
    with pytest.raises(ConfigurationError) as exc:
        load_scenario(path)
    msg = str(exc.value)
    assert "start.translation_mm = [1.0, 1.0" in msg and "…" in msg and len(msg) < 400, msg
