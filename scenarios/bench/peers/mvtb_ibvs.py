"""Peer run: Peter Corke's machinevision-toolbox-python ``IBVS`` class on one request.

Runs INSIDE an isolated environment (the toolbox needs full opencv-python, which clashes with
our opencv-python-headless); started by
:func:`scenarios.bench.peers.mvtb.run_mvtb`. Imports only the
toolbox, spatialmath, numpy and the standard library. One JSON request on stdin, one JSON
answer on stdout (anything the peer prints goes to stderr).

Conventions, read from the toolbox source (machinevisiontoolbox/VisualServo.py, Camera.py of
version 2.4.1) and checked on a run:

* Camera. ``CentralCamera(f=(fx, fy), rho=1, pp=(cx, cy), imagesize=(w, h))``; its pose is
  T_world_cam and ``project_point`` is p̃ = K [I 0] T_world_cam⁻¹ P̃, K = [[fx,0,cx],[0,fy,cy]],
  i.e. the same optical frame as ours: x right, y down, z forward (looking along +z), pixels
  (u, v) with u = fx·X/Z + cx, v = fy·Y/Z + cy. No axis flip.
* Interaction matrix. ``visjac_p(uv, Z)`` = K[:2,:2] · L_x (Chaumette's point L, rows
  [-1/Z, 0, x/Z, xy, -(1+x²), y] and [0, -1/Z, y/Z, 1+y², -xy, -x]) at the CURRENT pixels: a
  CURRENT L̂ in pixel units. ``depth=None``: the true current depths (Z of T_world_cam⁻¹ P);
  a number: that constant for every point; ``depthest=True``: its recursive estimator from
  the last pixel motion and twist (no estimate on step 0, where the true depths are used).
* Control law. e = uv − p* (stacked u1, v1, u2, …); v = −λ pinv(J) e with λ = ``lmbda``
  applied once per iteration (no time step): v is the displacement of one iteration.
* Twist. (vx, vy, vz, wx, wy, wz) in the CURRENT camera frame; pose update
  T ← trnorm(T · trnorm(I + [v]^)) (``SE3.Delta`` is first order, then re-orthonormalised; the
  ``@=`` product normalises again): a right product, not exp(v), not Δ(v)·T.
* History. ``history[k].p`` = pixels at the pose BEFORE step k, ``history[k].pose`` = pose
  AFTER step k, ``history[k].vel`` = ``SE3.Delta(v).delta()`` (v up to second order).
  The exact commanded v is captured here by wrapping ``SE3.Delta`` during the recorded run.

We drive ``init()`` and ``step(k)`` ourselves (not ``run``: it prints and may pause for
graphics), with ``graphics=False`` and ``eterm=0`` so that all N steps are taken.
"""

import json
import sys
import time

import machinevisiontoolbox as mvtb
import numpy as np
import spatialmath.base as smb
from machinevisiontoolbox import IBVS, CentralCamera
from spatialmath import SE3

TWIST = "(vx, vy, vz, wx, wy, wz) in the current camera frame; metres, radians per iteration"


def _se3(T) -> SE3:
    return SE3(smb.trnorm(np.asarray(T, dtype=float)))


def _make(req: dict) -> IBVS:
    """A fresh peer IBVS object for the request (camera at the start pose)."""
    cam = CentralCamera(
        f=(req["fx"], req["fy"]),
        rho=1,
        pp=(req["cx"], req["cy"]),
        imagesize=(int(req["width"]), int(req["height"])),
    )
    P = np.asarray(req["points_world"], dtype=float).T  # (3, n)
    pose_0 = _se3(req["T_world_cam0"])
    p_d = cam.project_point(P, pose=_se3(req["T_world_cam_star"]))
    return IBVS(
        cam,
        P=P,
        p_d=p_d,
        pose_0=pose_0,
        lmbda=float(req["gain"]),
        depth=req.get("depth"),
        depthest=bool(req.get("depthest", False)),
        eterm=0.0,
        graphics=False,
    )


def _steps(ibvs: IBVS, n: int) -> int:
    """init() + up to n steps; returns the number of steps taken."""
    ibvs.init()
    for k in range(n):
        if ibvs.step(k) < 0:  # pinv failed
            return k
    return n


def _record(req: dict) -> dict:
    """One run with the commanded twists captured; the trajectory as plain lists."""
    ibvs = _make(req)
    commanded = []
    delta, original = SE3.Delta, SE3.__dict__["Delta"]

    def spy(d):
        commanded.append(np.asarray(d, dtype=float).ravel().copy())
        return delta(d)

    SE3.Delta = spy
    try:
        taken = _steps(ibvs, int(req["steps"]))
    finally:
        SE3.Delta = original
    h = ibvs.history
    out = {
        "steps_taken": taken,
        "T_world_cam": [_se3(req["T_world_cam0"]).A.tolist()] + [x.pose.A.tolist() for x in h],
        "v": [c.tolist() for c in commanded],
        "v_history": [np.asarray(x.vel).tolist() for x in h],
        "pixels": [np.asarray(x.p).T.tolist() for x in h],
        "error_norm_px": [float(x.enorm) for x in h],
    }
    if ibvs.depthest:
        out["depth_estimates"] = [
            np.asarray(x.Z_est).tolist() if np.any(x.Z_est) else None for x in h
        ]
        out["depth_true"] = [np.asarray(x.Z_true).tolist() for x in h]
    return out


def _time(req: dict) -> float:
    """Median over repeats of (init + N steps wall time) / N, in ms; fresh object each time."""
    n = int(req["steps"])
    samples = []
    for _ in range(max(1, int(req.get("repeats", 5)))):
        ibvs = _make(req)
        t0 = time.perf_counter()
        _steps(ibvs, n)
        samples.append((time.perf_counter() - t0) / n * 1e3)
    return float(np.median(samples))


def main() -> None:
    stdout, sys.stdout = sys.stdout, sys.stderr  # keep the peer's prints off the answer
    req = json.load(sys.stdin)
    out = {"version": getattr(mvtb, "__version__", None), **_record(req)}
    out["ms_per_iteration"] = _time(req)
    out["v_frame"] = TWIST
    out["v_note"] = "v: commanded −λ pinv(J)e; v_history: the peer's history vel (Delta(v).delta())"
    out["pose_update"] = "T <- trnorm(T @ trnorm(I + skewa(v))), right product, first order"
    out["pixels_note"] = "pixels[k] (n x 2, u v) at the pose before step k, i.e. T_world_cam[k]"
    out["depth_mode"] = (
        "depthest"
        if req.get("depthest")
        else "true current"
        if req.get("depth") is None
        else "constant"
    )
    json.dump(out, stdout, allow_nan=False)  # NaN fails loudly here, never reaches us
    stdout.write("\n")


if __name__ == "__main__":
    main()
