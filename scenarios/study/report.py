"""The report of a study's data set: figures (PNG) and a Markdown summary, from the Parquet parts.

Usage: uv run scenarios/study_report.py DIR [DIR ...] [--out REPORT_DIR] [--readme]

For each data set DIR (written by scenarios/study.py) it writes into DIR/report/:

* ``convergence.png``: P(converged) with Wilson 95 % intervals against the depth-error
  magnitude, one curve per L̂ (when the depth error varies);
* ``basins.png``: maps of the majority outcome over the start rotation about the optical axis
  × the other varying start / depth factor, one panel per L̂ (when roll_deg varies);
* ``retreat.png``: the largest camera retreat along the optical axis (mm, median and 90 %
  range) against the rotation about the optical axis, at the desired distance;
* ``summary.md``: the outcome counts, P(converged) per cell with its interval, and for the
  near-goal runs (the base's start) the confusion table of the local prediction at s*
  (max Re eig Q < 0) against the outcome, in both directions.

With several DIRs, ``--out`` (default out/studies/report) gets ``compare.png``: the
convergence curves of every data set on one figure. ``--readme`` writes the headline findings
into README.md (block "studies") and the long tables into docs/studies.md.
"""

from __future__ import annotations

import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from controllers.errors import ConfigurationError
from scenarios.core import palette as figures
from scenarios.core.cli import OneLineParser
from scenarios.core.readme_blocks import README, write_block
from scenarios.study.execute import read_dataset

DOCS = README.parent / "docs" / "studies.md"
SCRIPT = "scenarios/study_report.py"
OUTCOME_COLOURS = {
    "converged": figures.STABLE,
    "local_minimum": "#ff7f0e",
    "diverged": figures.UNSTABLE,
    "features_lost": "#9467bd",
    "joint_limit": "#8c564b",
    "singular": "#e377c2",
    "iteration_cap": "#7f7f7f",
    "law_undefined": figures.DISCARDED,
    "error": "#000000",
    "interrupted": "#17becf",
}
CHOICE_COLOURS = {"desired": figures.XYZ[0], "current": figures.CURRENT, "mean": figures.XYZ[1]}
#: the start factors at their neutral value: a near-goal run starts at the base's own pose
NEUTRAL_START = {"roll_deg": 0.0, "rotation_deg": 0.0, "translation_mm": 0.0, "distance_ratio": 1.0}


def wilson(k, n, z: float = 1.959964) -> tuple[np.ndarray, np.ndarray]:
    """Wilson score interval (95 % for the default z) of a proportion k/n; (lo, hi), NaN if
    n = 0 (works on arrays)."""
    k, n = np.asarray(k, dtype=float), np.asarray(n, dtype=float)
    with np.errstate(invalid="ignore", divide="ignore"):
        p = k / n
        den = 1.0 + z * z / n
        centre = (p + z * z / (2 * n)) / den
        half = z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return centre - half, centre + half


@dataclass(frozen=True, eq=False)
class Data:
    """A data set as numpy columns, with its manifest."""

    name: str
    description: str
    cols: dict
    grid: tuple
    #: (parts found, chunks of the study): a study stopped before the end is reported as such
    parts: tuple[int, int] = (0, 0)

    @property
    def label(self) -> str:
        done, total = self.parts
        return self.name + ("" if done == total else f" (partial: {done} of {total} chunks)")

    @property
    def n(self) -> int:
        return len(self.cols["run"])

    def varies(self, name: str) -> bool:
        return len(np.unique(self.cols[name])) > 1


def load(folder: Path) -> Data:
    folder = Path(folder)
    mpath = folder / "study.json"
    if not mpath.is_file():
        raise ConfigurationError(f"{folder}: not a study folder (no study.json)")
    m = json.loads(mpath.read_text())
    table = read_dataset(folder)
    cols = {c: table.column(c).to_numpy(zero_copy_only=False) for c in table.column_names}
    for c in ("pred_routh_hurwitz", "pred_stable"):
        cols[c] = np.array([None if v is None else bool(v) for v in table.column(c).to_pylist()])
    parts = (len(list(folder.glob("part-*.parquet"))), int(m.get("chunks", 0)))
    return Data(m["name"], m.get("description", ""), cols, tuple(m.get("grid", ())), parts)


def rate(d: Data, mask: np.ndarray, outcome: str = "converged"):
    """(k, n, p, lo, hi) of ``outcome`` among the runs of ``mask``."""
    n = int(mask.sum())
    k = int((d.cols["outcome"][mask] == outcome).sum())
    lo, hi = wilson(k, n)
    return k, n, (k / n if n else math.nan), float(lo), float(hi)


def convergence_table(d: Data) -> list[dict]:
    """P(converged) per (L̂, depth error) among the runs at the neutral start (if any vary,
    over all of them otherwise)."""
    base = near_goal(d)
    base = base if base.any() else np.ones(d.n, bool)
    rows = []
    for choice in _levels(d, "interaction"):
        for rho in _levels(d, "depth_error"):
            m = base & (d.cols["interaction"] == choice) & (d.cols["depth_error"] == rho)
            k, n, p, lo, hi = rate(d, m)
            rows.append(dict(choice=choice, rho=float(rho), k=k, n=n, p=p, lo=lo, hi=hi))
    return rows


def _levels(d: Data, name: str):
    return sorted(np.unique(d.cols[name]).tolist())


def near_goal(d: Data) -> np.ndarray:
    m = np.ones(d.n, bool)
    for key, v in NEUTRAL_START.items():
        m &= d.cols[key] == v
    return m


def confusion(d: Data, choice: str | None = None) -> dict:
    """Near-goal runs with a prediction: counts of (predicted stable?, outcome)."""
    m = near_goal(d) & np.array([v is not None for v in d.cols["pred_stable"]])
    if choice is not None:
        m &= d.cols["interaction"] == choice
    out: dict = {}
    for pred, o in zip(d.cols["pred_stable"][m], d.cols["outcome"][m]):
        key = ("stable" if pred else "unstable", o)
        out[key] = out.get(key, 0) + 1
    return out


# --- figures -------------------------------------------------------------------------------------
def _depth_unit(d: Data) -> str:
    models = _levels(d, "depth_model")
    return {
        "uniform": "ρ (per-point relative depth error, ẑ_i = (1 + ε_i) Z_i, |ε_i| ≤ ρ)",
        "planar": "tilt of the assumed plane normal n̂ (°)",
        "scale": "depth scale error c − 1 (ẑ = c Z)",
    }.get(models[0] if len(models) == 1 else "", "depth-error magnitude")


def plot_convergence(ax, d: Data, label_prefix: str = "", style: str = "-o") -> None:
    rows = convergence_table(d)
    for choice in _levels(d, "interaction"):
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
    rhos = _levels(d, "depth_error")
    known = np.array([v is not None for v in d.cols["pred_stable"]])
    stable = [
        np.mean(d.cols["pred_stable"][base & known & (d.cols["depth_error"] == r)].astype(bool))
        for r in rhos
    ]
    ax.plot(rhos, stable, "k--", lw=1.2, label="predicted stable at s* (max Re eig Q < 0)")
    plot_convergence(ax, d)
    ax.set_title(f"{d.label}: convergence vs depth error ({d.n} runs)")
    return figures.save(fig, path)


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
    rest = [v for v in _levels(d, "depth_error")] if y != "depth_error" else [None]
    choices = _levels(d, "interaction")
    names = list(OUTCOME_COLOURS)
    size = (4.6 * len(choices), 3.6 * len(rest) + 0.8)
    fig, axes = plt.subplots(len(rest), len(choices), figsize=size, squeeze=False,
                             layout="constrained")  # fmt: skip
    xs, yv = np.array(_levels(d, "roll_deg")), np.array(_levels(d, y))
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
    return figures.save(fig, path)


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
    ratios = np.array(_levels(d, "distance_ratio"))
    nearest = float(ratios[np.argmin(np.abs(ratios - 1.0))])
    m = d.cols["distance_ratio"] == nearest
    fig, ax = plt.subplots(figsize=(8, 5), layout="constrained")
    xs = np.array(_levels(d, "roll_deg"))
    for choice in _levels(d, "interaction"):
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
    return figures.save(fig, path)


# --- Markdown ------------------------------------------------------------------------------
def _pct(k: int, n: int) -> str:
    if not n:
        return "—"
    lo, hi = wilson(k, n)
    return f"{100 * k / n:.1f} % [{max(0.0, 100 * lo):.1f}, {min(100.0, 100 * hi):.1f}]"


def md_counts(d: Data) -> str:
    names = np.unique(d.cols["outcome"])
    lines = ["| L̂ | runs | " + " | ".join(names) + " |", "|---|---:|" + "---:|" * len(names)]
    for choice in _levels(d, "interaction"):
        m = d.cols["interaction"] == choice
        cells = [str(int((d.cols["outcome"][m] == o).sum())) for o in names]
        lines.append(f"| {choice} | {int(m.sum())} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def md_convergence(d: Data) -> str:
    rows = convergence_table(d)
    choices = _levels(d, "interaction")
    lines = ["| depth error | " + " | ".join(f"{c.upper()}: P(converged) [95 %]" for c in choices)
             + " |", "|---:|" + "---|" * len(choices)]  # fmt: skip
    for rho in _levels(d, "depth_error"):
        cells = [next(_pct(q["k"], q["n"]) for q in rows if q["choice"] == c and q["rho"] == rho)
                 for c in choices]  # fmt: skip
        lines.append(f"| {rho:g} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def md_confusion(d: Data) -> str:
    """Local prediction vs outcome for the near-goal runs, both error directions."""
    lines = [
        "| L̂ | predicted | runs | converged | iteration cap | local minimum | diverged | "
        "features lost | other | predicted stable, did not converge | predicted unstable, "
        "converged |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---|---|",
    ]
    for choice in _levels(d, "interaction"):
        c = confusion(d, choice)
        for pred in ("stable", "unstable"):
            n = sum(v for (p, _), v in c.items() if p == pred)
            if not n:
                continue
            kinds = ("converged", "iteration_cap", "local_minimum", "diverged", "features_lost")
            get = [c.get((pred, o), 0) for o in kinds]
            other = n - sum(get)
            wrong_s = n - get[0] if pred == "stable" else None
            wrong_u = get[0] if pred == "unstable" else None
            lines.append(
                f"| {choice} | {pred} | {n} | " + " | ".join(map(str, get)) + f" | {other} | "
                + ("—" if wrong_s is None else f"{wrong_s} ({_pct(wrong_s, n)})") + " | "
                + ("—" if wrong_u is None else f"{wrong_u} ({_pct(wrong_u, n)})") + " |"
            )  # fmt: skip
    return "\n".join(lines)


def summary_md(d: Data, pngs: list[Path]) -> str:
    parts = [f"# Study {d.label}", "", d.description, "", f"{d.n} runs.", "",
             "## Outcomes", "", md_counts(d)]  # fmt: skip
    if d.varies("depth_error"):
        parts += ["", "## P(converged) vs depth error (near-goal start)", "", md_convergence(d)]
    if near_goal(d).any():
        parts += ["", "## Local prediction at s* vs outcome (near-goal runs)", "", md_confusion(d)]
    parts += ["", "## Figures", ""] + [f"- `{p.name}`" for p in pngs]
    return "\n".join(parts) + "\n"


def report(folder: Path) -> tuple[Data, list[Path]]:
    d = load(folder)
    out = Path(folder) / "report"
    out.mkdir(parents=True, exist_ok=True)
    figures.style()
    pngs = [p for p in (
        figure_convergence(d, out / "convergence.png") if d.varies("depth_error") else None,
        figure_basins(d, out / "basins.png"),
        figure_retreat(d, out / "retreat.png"),
    ) if p is not None]  # fmt: skip
    (out / "summary.md").write_text(summary_md(d, pngs))
    return d, pngs


def figure_compare(datas: list[Data], path: Path) -> Path:
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(9, 5.5), layout="constrained")
    for d, st in zip(datas, ("-o", "--s", ":^", "-.v")):
        if d.varies("depth_error") and not d.varies("roll_deg"):  # near-goal studies only
            plot_convergence(ax, d, f"{d.label}: ", st)
    ax.set_title("P(converged) vs depth error, every data set")
    ax.legend(fontsize=8, loc="lower left")
    return figures.save(fig, path)


def headline(datas: list[Data]) -> str:
    """The README's findings: per data set with a varying depth error, the largest ρ at which
    P(converged) ≥ 50 % for each L̂, and the local test's two error rates near the goal."""
    lines = ["| study | runs | L̂ | P(converged) at the smallest / largest error | largest "
             "error level with P ≥ 50 % | predicted stable, not converged | predicted unstable, "
             "converged |", "|---|---:|---|---|---:|---|---|"]  # fmt: skip
    for d in datas:
        if d.varies("roll_deg"):  # a basin study: its own table (headline_basins)
            continue
        rows = convergence_table(d) if d.varies("depth_error") else []
        for choice in _levels(d, "interaction"):
            r = [q for q in rows if q["choice"] == choice and q["n"]]
            ok = [q["rho"] for q in r if q["p"] >= 0.5]
            c = confusion(d, choice)
            ns = sum(v for (p, _), v in c.items() if p == "stable")
            nu = sum(v for (p, _), v in c.items() if p == "unstable")
            ws, wu = ns - c.get(("stable", "converged"), 0), c.get(("unstable", "converged"), 0)
            ends = (f"{_pct(r[0]['k'], r[0]['n'])} / {_pct(r[-1]['k'], r[-1]['n'])}" if r
                    else _pct(*rate(d, d.cols["interaction"] == choice)[:2]))  # fmt: skip
            lines.append(
                f"| {d.label} | {int((d.cols['interaction'] == choice).sum())} | {choice} | {ends} "
                f"| {max(ok) if ok else '—'} | {ws}/{ns} | {wu}/{nu} |"
            )
    return "\n".join(lines)


def headline_basins(datas: list[Data]) -> str:
    """For data sets over the start roll: the share of the start grid that converges per L̂
    and depth error, and the median largest retreat (mm) at the desired distance."""
    lines = ["| study | L̂ | depth error | starts | P(converged) over the start grid | median "
             "retreat at roll 0° / 90° / 180° (mm) |", "|---|---|---:|---:|---|---|"]  # fmt: skip
    for d in datas:
        if not d.varies("roll_deg"):
            continue
        ratios = np.array(_levels(d, "distance_ratio"))
        at = d.cols["distance_ratio"] == float(ratios[np.argmin(np.abs(ratios - 1.0))])
        for choice in _levels(d, "interaction"):
            for rho in _levels(d, "depth_error"):
                m = (d.cols["interaction"] == choice) & (d.cols["depth_error"] == rho)
                k, n = rate(d, m)[:2]
                med = []
                for roll in (0.0, 90.0, 180.0):
                    r = d.cols["max_retreat_mm"][m & at & (d.cols["roll_deg"] == roll)]
                    r = r[np.isfinite(r.astype(float))].astype(float)
                    med.append(f"{np.median(r):.0f}" if len(r) else "—")
                lines.append(f"| {d.label} | {choice} | {rho:g} | {n} | {_pct(k, n)} | "
                             + " / ".join(med) + " |")  # fmt: skip
    return "\n".join(lines) if len(lines) > 2 else ""


def main(argv=None) -> int:
    p = OneLineParser(description=__doc__.split("\n\n")[0])
    p.add_argument("dirs", nargs="+", type=Path, metavar="DIR", help="study data sets")
    p.add_argument("--out", type=Path, default=Path("out/studies/report"))
    p.add_argument("--readme", action="store_true", help="write README and docs/studies.md")
    args = p.parse_args(argv)
    try:
        datas = [load(f) for f in args.dirs]
    except ConfigurationError as exc:
        p.error(str(exc))
    for folder in args.dirs:
        d, pngs = report(folder)
        print(f"{d.name}: {d.n} runs → " + ", ".join(str(x) for x in pngs)
              + f", {Path(folder) / 'report' / 'summary.md'}")  # fmt: skip
    if len(datas) > 1:
        print(f"comparison → {figure_compare(datas, args.out / 'compare.png')}")
    if args.readme:
        write_readme(datas)
    return 0


def write_readme(datas: list[Data]) -> None:
    text = (
        "Near-goal starts (the paper's ~1 mm / ~1°), P(converged) with Wilson 95 % intervals; "
        "the last two columns count the paper's local test (max Re eig Q at s*) against the "
        "outcome, both ways:\n\n" + headline(datas)
    )
    basins = headline_basins(datas)
    if basins:
        text += "\n\nBasins: the whole start grid (roll about the optical axis × start distance):"
        text += "\n\n" + basins
    text += "\n\nDetails, caveats and the full tables: docs/studies.md."
    write_block("studies", SCRIPT, text)
    for d in datas:
        body = [f"### {d.label}: {d.description} ({d.n} runs)", "", md_counts(d)]
        if d.varies("depth_error"):
            body += ["", md_convergence(d)]
        if near_goal(d).any():
            body += ["", md_confusion(d)]
        write_block(f"studies-{d.name}", SCRIPT, "\n".join(body), readme=DOCS)
    print(f"README.md (block studies) and {DOCS.name} written", file=sys.stderr)
