"""Our free-flying camera beside Corke's machinevision-toolbox-python ``IBVS``, in one run.

The same scenario for both: 6 points on a plane 0.6 m in front of the desired camera,
fx = fy = 554.3 px, 640×480, a start turned 30° about the optical axis and 5 cm back, CURRENT
L̂ with the true current depths, gain 0.1 per iteration, 200 iterations. The peer runs in an
isolated environment (it needs full OpenCV): ``scenarios/bench/peers/mvtb.py``.

Ours runs with the pose update T·exp(v) (our default, exact for a constant twist) and with the
peer's own first-order update trnorm(T·Δ(v)) (``integrator = "first_order"``): the second shows
that the two loops compute the same thing, the first how much the integrator alone moves the
path. Ours is the one runner (scenarios.core.runner.run) on :func:`our_scenario`, the same
problem as a :class:`scenarios.core.scenario.Scenario` on the free-flying camera, and the
compiled single run (:func:`controllers.kernels.servo_single_kernel`, the free camera's loop
with the ideal sensor and no observer) on the same problem. Speed: median time per iteration
over repeats (the generic loop: its own time per step; the kernel: the whole call, set-up
included, over the peer's step count), in-process for all, and the ratio; goal (issue 17): the
kernel ≥ 10× the peer per iteration, on the peer's path (≤ 1e-9 m with the peer's update).
Also the kernels' start: first call in a new process, compiling (empty numba cache) or loading.

    uv run scenarios/bench.py peer [--steps N] [--repeats R] [--readme]
"""

from __future__ import annotations

import math
import os
import sys
import time

import numpy as np

from controllers.depth import ExactDepth
from controllers.ibvs import ConstantGain, TwistLimit
from controllers.lie import offset_pose
from controllers.outcome import OutcomeCriteria
from scenarios.bench.batch import start_line, start_times
from scenarios.core import runner
from scenarios.core.cli import OneLineParser, positive_int
from scenarios.core.readme_blocks import write_block
from scenarios.core.scenario import Scenario
from sim.scene import CameraConfig

POINTS = np.array(
    [[0.1, 0.07], [-0.1, 0.07], [-0.1, -0.07], [0.1, -0.07], [0.03, 0.02], [-0.05, 0.045]]
)
DEPTH = 0.6
W, H, F = 640, 480, 554.3  # image (px) and focal length fx = fy (px); centre ((W−1)/2, (H−1)/2)
CAMERA = CameraConfig(width=W, height=H, fovy_deg=math.degrees(2.0 * math.atan(0.5 * H / F)))
GAIN = 0.1  # per iteration: λ = 0.1 with Δt = 1
START_TRANSLATION = (0.0, 0.0, -0.05)  # m, in the desired camera frame
START_ROTATION = (0.0, 0.0, math.radians(30.0))  # θu (rad)


def our_scenario(steps: int, integrator: str) -> Scenario:
    """The peer's problem on our free-flying camera: CURRENT L̂ with the true depths, no
    saturation, and tolerances no run reaches, so that every one of the ``steps`` + 1
    iterations is run, like the peer's fixed step count."""
    crit = OutcomeCriteria(
        feature_tol_px=1e-300, translation_tol=1e-300, rotation_tol=1e-300, twist_dead=1e-300
    )
    return Scenario.from_points(
        "peer_mvtb",
        np.c_[POINTS, np.full(len(POINTS), DEPTH)],
        ExactDepth(),
        world="free_camera",
        features="ideal",
        choice="current",
        gain=ConstantGain(GAIN),
        limit=TwistLimit(math.inf, math.inf),
        initial_translation=START_TRANSLATION,
        initial_rotation=START_ROTATION,
        camera=CAMERA,
        control_period=1.0,
        steps=steps + 1,
        criteria=crit,
        integrator=integrator,
    )


def scenario() -> dict:
    """The problem as the peer takes it: world frame = the desired camera frame."""
    X = np.c_[POINTS, np.full(len(POINTS), DEPTH)]
    T0 = offset_pose(np.eye(4), START_TRANSLATION, START_ROTATION)
    return {"points_world": X, "T_world_cam0": T0, "T_world_cam_star": np.eye(4)}


def ours(steps: int, integrator: str) -> tuple[np.ndarray, float]:
    """The camera positions along our path (steps + 1, 3) in the desired camera frame and
    the time per iteration (s)."""
    res = runner.run(our_scenario(steps, integrator), runner.RunOptions())
    # the loop's own time per step (the set-up and the trace's assembly are once per run)
    return res.trace.translation_error, 1e-3 * res.result.timings["loop_ms_per_step"]


def peer(steps: int, repeats: int) -> dict:
    from scenarios.bench.peers.mvtb import run_mvtb

    sc = scenario()
    K = CAMERA.intrinsics
    req = {
        **sc,
        "fx": K.fx,
        "fy": K.fy,
        "cx": K.cx,
        "cy": K.cy,
        "width": W,
        "height": H,
        "gain": GAIN,
        "steps": steps,
        "depth": None,
        "depthest": False,
        "repeats": repeats,
    }
    return run_mvtb(req)


def kernel_repeats(repeats: int) -> int:
    """The kernel's repeats: at least 21 (a call takes a millisecond)."""
    return max(repeats, 21)


def kernel(steps: int, integrator: str) -> tuple[np.ndarray, float]:
    """The compiled single run on the same problem: the camera positions (steps + 1, 3) and
    the time per iteration (s: the whole call over ``steps``, as the peer counts)."""
    from controllers.kernels import servo_single_kernel
    from scenarios.paper import common as pc

    scn = our_scenario(steps, integrator)
    X, z_hat_star, T0 = pc.batch_problem(scn)
    kw = pc.batch_settings(scn)
    ones = np.ones(len(z_hat_star))  # CURRENT L̂ with the true current depths
    t = time.perf_counter()
    one = servo_single_kernel(X, z_hat_star, T0, **kw, depth_ratio=ones, integrator=integrator)
    return one.positions, (time.perf_counter() - t) / steps


def run(steps: int, repeats: int) -> dict:
    os.environ.setdefault("NUMBA_NUM_THREADS", "1")  # read when a kernel imports numba
    ans = peer(steps, repeats)
    p_path = np.array(ans["T_world_cam"])[:, :3, 3]
    rows = {}
    for integ in ("first_order", "exp"):
        kernel(steps, integ)  # compiled (or loaded from the cache) before timing
        times = []
        for _ in range(kernel_repeats(repeats)):
            path, dt = kernel(steps, integ)
            times.append(dt)
        n = min(len(path), len(p_path))
        rows[f"kernel_{integ}"] = {
            "max_position_difference_mm": 1e3 * float(np.abs(path[:n] - p_path[:n]).max()),
            "final_position_error_mm": 1e3 * float(np.linalg.norm(path[n - 1])),
            "us_per_iteration": 1e6 * float(np.median(times)),
        }
    for integ in ("first_order", "exp"):
        times = []
        for _ in range(repeats):
            path, dt = ours(steps, integ)
            times.append(dt)
        n = min(len(path), len(p_path))
        rows[integ] = {
            "max_position_difference_mm": 1e3 * float(np.abs(path[:n] - p_path[:n]).max()),
            "final_position_error_mm": 1e3 * float(np.linalg.norm(path[n - 1])),
            "us_per_iteration": 1e6 * float(np.median(times)),
        }
    return {
        "peer": ans,
        "peer_us": 1e3 * float(ans["ms_per_iteration"]),
        "ours": rows,
        "steps": steps,
        "repeats": repeats,
        "start": start_times(),
    }


def block(r: dict) -> str:
    v = r["peer"].get("version", "?")
    lines = [
        f"Free camera vs machinevision-toolbox-python {v} `IBVS` on one scenario (6 points at "
        f"0.6 m, start 30° about the optical axis and 5 cm back, CURRENT L̂ with true depths, "
        f"gain 0.1 per iteration, {r['steps']} iterations; median of {r['repeats']} runs each "
        f"({kernel_repeats(r['repeats'])} for the compiled run), "
        "in one run of `uv run scenarios/bench.py peer`):",
        "",
        "| ours, pose update | max camera-position difference to the peer along the path (mm) "
        "| final position error (mm) | µs / iteration | speed vs the peer |",
        "|---|---|---|---|---|",
    ]
    names = {
        "kernel_first_order": "compiled single run, trnorm(T·Δ(v)) (the peer's)",
        "kernel_exp": "compiled single run, T·exp(v) (ours)",
        "first_order": "generic loop, trnorm(T·Δ(v)) (the peer's)",
        "exp": "generic loop, T·exp(v) (ours)",
    }
    for key, row in r["ours"].items():
        lines.append(
            f"| {names[key]} | {row['max_position_difference_mm']:.3g} | "
            f"{row['final_position_error_mm']:.2g} | {row['us_per_iteration']:.3g} | "
            f"{r['peer_us'] / row['us_per_iteration']:.3g}× |"
        )
    lines.append(f"| the peer | — | — | {r['peer_us']:.0f} | 1× |")
    k = r["ours"]["kernel_first_order"]
    speed = r["peer_us"] / k["us_per_iteration"]
    on_path = k["max_position_difference_mm"] <= 1e-6
    lines += [
        "",
        f"Goal (compiled single run ≥ 10× the peer per iteration, on its path to ≤ 1e-9 m): "
        f"{'met' if speed >= 10 and on_path else '**not met**'} ({speed:.0f}×, "
        f"{1e-3 * k['max_position_difference_mm']:.1e} m). " + start_line(r["start"]),
    ]
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = OneLineParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=positive_int, default=200)
    ap.add_argument("--repeats", type=positive_int, default=7)
    ap.add_argument("--readme", action="store_true", help="rewrite the README block")
    args = ap.parse_args(argv)
    if args.steps < 1 or args.repeats < 1:
        ap.error("--steps and --repeats must be ≥ 1")
    try:
        r = run(args.steps, args.repeats)
    except RuntimeError as exc:
        print(f"{ap.prog}: error: {exc}".splitlines()[0], file=sys.stderr)
        return 2
    text = block(r)
    print(text)
    if args.readme:
        write_block("peer", "scenarios/bench.py peer", text)
    return 0
