"""The figures of a study's report (PNG): convergence against the depth error, basins of
attraction over the start, the camera's retreat, the observed against the predicted rate, and
every data set's curves on one figure."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from scenarios.core import palette
from scenarios.study.stats import (
    RATE_BAND,
    Data,
    convergence_table,
    near_goal,
    rate_agreement,
    rate_skip,
)

OUTCOME_COLOURS = {
    "converged": palette.STABLE,
    "local_minimum": "#ff7f0e",
    "diverged": palette.UNSTABLE,
    "features_lost": "#9467bd",
    "joint_limit": "#8c564b",
    "singular": "#e377c2",
    "iteration_cap": "#7f7f7f",
    "law_undefined": palette.DISCARDED,
    "error": "#000000",
    "interrupted": "#17becf",
}
CHOICE_COLOURS = {"desired": palette.XYZ[0], "current": palette.CURRENT, "mean": palette.XYZ[1]}


def _depth_unit(d: Data) -> str:
    models = d.levels("depth_model")
    return {
        "uniform": "ρ (per-point relative depth error, ẑ_i = (1 + ε_i) Z_i, |ε_i| ≤ ρ)",
        "planar": "tilt of the assumed plane normal n̂ (°)",
        "scale": "depth scale error c − 1 (ẑ = c Z)",
    }.get(models[0] if len(models) == 1 else "", "depth-error magnitude")


def plot_convergence(ax, d: Data, label_prefix: str = "", style: str = "-o") -> None:
    rows = convergence_table(d)
    for choice in d.levels("interaction"):
        r = [x for x in rows if x["choice"] == choice and x["n"]]
        x = np.array([q["rho"] for q in r])
        p = np.array([q["p"] for q in r])
        err = np.array([[q["p"] - q["lo"] for q in r], [q["hi"] - q["p"] for q in r]])
        err = np.maximum(err, 0.0)  # rounding at p = 0 or 1
        ax.errorbar(x, p, yerr=err, fmt=style, ms=4, capsize=3, color=CHOICE_COLOURS[choice],
                    label=f"{label_prefix}{choice.upper()} L̂")  # fmt: skip
    ax.set_xlabel(_depth_unit(d))
    ax.set_ylabel("P(converged) (Wilson 95 % interval)")
    ax.set_ylim(-0.03, 1.03)
    ax.grid(alpha=0.3)
    ax.legend(loc="best")


def figure_convergence(d: Data, path: Path) -> Path:
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 5), layout="constrained")
    base = near_goal(d) if near_goal(d).any() else np.ones(d.n, bool)
    rhos = d.levels("depth_error")
    known = np.array([v is not None for v in d.cols["pred_stable"]])
    stable = [
        np.mean(d.cols["pred_stable"][base & known & (d.cols["depth_error"] == r)].astype(bool))
        for r in rhos
    ]
    ax.plot(rhos, stable, "k--", lw=1.2, label="predicted stable at s* (max Re eig Q < 0)")
    plot_convergence(ax, d)
    ax.set_title(f"{d.label}: convergence vs depth error ({d.n} runs)")
    return palette.save(fig, path)


def figure_basins(d: Data, path: Path) -> Path | None:
    """Majority outcome over roll × the other varying factor, one panel per L̂ (and per
    depth-error level when that is not the map's y axis)."""
    import matplotlib.pyplot as plt
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Patch

    ys = [k for k in ("distance_ratio", "depth_error", "rotation_deg", "translation_mm")
          if d.varies(k)]  # fmt: skip
    if not d.varies("roll_deg") or not ys:
        return None
    y = ys[0]
    rest = [v for v in d.levels("depth_error")] if y != "depth_error" else [None]
    choices = d.levels("interaction")
    names = list(OUTCOME_COLOURS)
    size = (4.6 * len(choices), 3.6 * len(rest) + 0.8)
    fig, axes = plt.subplots(len(rest), len(choices), figsize=size, squeeze=False,
                             layout="constrained")  # fmt: skip
    xs, yv = np.array(d.levels("roll_deg")), np.array(d.levels(y))
    for r, rho in enumerate(rest):
        for c, choice in enumerate(choices):
            grid = np.full((len(yv), len(xs)), np.nan)
            m0 = d.cols["interaction"] == choice
            if rho is not None:
                m0 &= d.cols["depth_error"] == rho
            for i, yy in enumerate(yv):
                for j, xx in enumerate(xs):
                    o = d.cols["outcome"][m0 & (d.cols[y] == yy) & (d.cols["roll_deg"] == xx)]
                    if len(o):
                        vals, counts = np.unique(o, return_counts=True)
                        grid[i, j] = names.index(vals[np.argmax(counts)])
            ax = axes[r, c]
            ax.pcolormesh(_edges(xs), _edges(yv), grid, cmap=ListedColormap(list(
                OUTCOME_COLOURS.values())), vmin=-0.5, vmax=len(names) - 0.5)  # fmt: skip
            ax.set_xlabel("start rotation about the optical axis (°)")
            ax.set_ylabel(_AXIS[y])
            t = f"{choice.upper()} L̂" + ("" if rho is None else f", depth error {rho:g}")
            ax.set_title(t)
    seen = sorted({o for o in d.cols["outcome"]}, key=names.index)
    fig.legend(handles=[Patch(color=OUTCOME_COLOURS[o], label=o.replace("_", " ")) for o in seen],
               loc="outside lower center", ncols=len(seen))  # fmt: skip
    fig.suptitle(f"{d.name}: basins of attraction (majority outcome of each cell)")
    return palette.save(fig, path)


_AXIS = {
    "distance_ratio": "start distance / desired distance",
    "depth_error": "depth-error magnitude",
    "rotation_deg": "start rotation about a random axis (°)",
    "translation_mm": "start translation (mm)",
}


def _edges(v: np.ndarray) -> np.ndarray:
    if len(v) == 1:
        return np.array([v[0] - 0.5, v[0] + 0.5])
    mid = 0.5 * (v[1:] + v[:-1])
    return np.r_[2 * v[0] - mid[0], mid, 2 * v[-1] - mid[-1]]


def figure_retreat(d: Data, path: Path) -> Path | None:
    """Largest retreat along the optical axis vs roll, at the desired start distance."""
    import matplotlib.pyplot as plt

    if not d.varies("roll_deg"):
        return None
    ratios = np.array(d.levels("distance_ratio"))
    nearest = float(ratios[np.argmin(np.abs(ratios - 1.0))])
    m = d.cols["distance_ratio"] == nearest
    fig, ax = plt.subplots(figsize=(8, 5), layout="constrained")
    xs = np.array(d.levels("roll_deg"))
    for choice in d.levels("interaction"):
        mc = m & (d.cols["interaction"] == choice)
        med, lo, hi = [], [], []
        for x in xs:
            r = d.cols["max_retreat_mm"][mc & (d.cols["roll_deg"] == x)].astype(float)
            r = r[np.isfinite(r)]
            med.append(np.median(r) if len(r) else np.nan)
            lo.append(np.percentile(r, 5) if len(r) else np.nan)
            hi.append(np.percentile(r, 95) if len(r) else np.nan)
        col = CHOICE_COLOURS[choice]
        ax.plot(xs, med, "-o", ms=3, color=col, label=f"{choice.upper()} L̂ (median)")
        ax.fill_between(xs, lo, hi, color=col, alpha=0.15)
    ax.set_xlabel("start rotation about the optical axis (°)")
    ax.set_ylabel("largest retreat along the optical axis (mm)")
    ax.grid(alpha=0.3)
    ax.legend(title="band: 5–95 % of the runs")
    ax.set_title(f"{d.name}: camera retreat vs rotation about the optical axis (start distance "
                 f"{nearest:g} × desired)", fontsize=10)  # fmt: skip
    return palette.save(fig, path)


def figure_compare(datas: list[Data], path: Path) -> Path:
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(9, 5.5), layout="constrained")
    for d, st in zip(datas, ("-o", "--s", ":^", "-.v")):
        if d.varies("depth_error") and not d.varies("roll_deg"):  # near-goal studies only
            plot_convergence(ax, d, f"{d.label}: ", st)
    ax.set_title("P(converged) vs depth error, every data set")
    ax.legend(fontsize=8, loc="lower left")
    return palette.save(fig, path)


def figure_rates(d: Data, path: Path) -> Path | None:
    """Observed against predicted (sampled) rate of the near-goal runs, the line y = x and the
    ±5 % band, the runs whose mode is resolvable in colour (one per L̂), the others grey; the
    share within the band in the title. None when the data set has no rates
    (:func:`scenarios.study.stats.rate_skip`)."""
    import matplotlib.pyplot as plt

    if rate_skip(d) is not None:
        return None
    a = rate_agreement(d)
    x, y = d.cols["pred_rate_sampled"].astype(float), d.cols["obs_rate"].astype(float)
    shown = a["near"] & np.isfinite(x) & np.isfinite(y)
    fig, ax = plt.subplots(figsize=(7.5, 6), layout="constrained")
    vals = np.r_[x[shown], y[shown]] if shown.any() else np.r_[x[a["near"] & np.isfinite(x)]]
    lo, hi = float(np.min(vals)), float(np.max(vals))
    pad = 0.05 * (hi - lo) if hi > lo else max(abs(lo), 1.0) * 0.1
    line = np.linspace(lo - pad, hi + pad, 200)
    ax.fill_between(line, line - RATE_BAND * np.abs(line), line + RATE_BAND * np.abs(line),
                    color="k", alpha=0.12, lw=0, label=f"±{100 * RATE_BAND:g} %")  # fmt: skip
    ax.plot(line, line, "k--", lw=1, label="y = x")
    ax.axhline(0, color="k", lw=0.5)
    ax.axvline(0, color="k", lw=0.5)
    other = shown & ~a["resolvable"]
    if other.any():
        ax.scatter(x[other], y[other], s=12, facecolors="none", edgecolors="#999999",
                   label="mode not resolvable within the budget")  # fmt: skip
    weak = shown & a["resolvable"] & ~a["excited"]
    if weak.any():
        ax.scatter(x[weak], y[weak], s=12, marker="x", color="#bbbbbb", lw=0.8,
                   label="resolvable, dominant mode hardly excited by the start")  # fmt: skip
    for choice in d.levels("interaction"):
        m = shown & a["excited"] & (d.cols["interaction"] == choice)
        if m.any():
            ax.scatter(x[m], y[m], s=14, color=CHOICE_COLOURS.get(choice, "k"), alpha=0.8,
                       label=f"{choice.upper()} L̂ (dominant mode excited)")  # fmt: skip

    def share(key: str) -> str:
        n, k = int(a[key].sum()), int((a[key] & a["within"]).sum())
        return f"{k} of {n} ({100 * k / n:.1f} %)" if n else "none"

    title = f"{d.label}: observed vs predicted rate, near-goal runs"
    ax.set_title(f"{title}\nwithin ±{100 * RATE_BAND:g} %: {share('resolvable')} of the "
                 f"resolvable runs,\n{share('excited')} of those whose start excites the "
                 "dominant mode", fontsize=10)  # fmt: skip
    ax.set_xlabel("predicted rate r_s = max ln|1 + λΔt μ_i| / Δt (1/s)")
    ax.set_ylabel("observed rate of ‖p − p*‖ (1/s)")
    ax.set_xlim(lo - pad, hi + pad)
    ax.set_ylim(lo - pad, hi + pad)
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", fontsize=8)
    return palette.save(fig, path)
