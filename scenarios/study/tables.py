"""The Markdown of a study's report: outcome counts, P(converged) per cell with its Wilson
interval, the local prediction against the outcome, the most surprising runs and the observed
rate against the predicted one (each run with the command that replays it), and the README's
headline tables."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from scenarios.study.replay import replay_command
from scenarios.study.stats import (
    DOMINANT_SHARE,
    RATE_BAND,
    Data,
    confusion,
    convergence_table,
    disagreements,
    largest_retreats,
    near_goal,
    rate,
    rate_agreement,
    rate_skip,
    wilson,
)

#: the outcome columns of the confusion table (the others are counted as "other")
CONFUSION_OUTCOMES = ("converged", "not_left_yet", "iteration_cap", "local_minimum", "diverged",
                      "features_lost")  # fmt: skip


def _pct(k: int, n: int) -> str:
    if not n:
        return "—"
    lo, hi = wilson(k, n)
    return f"{100 * k / n:.1f} % [{max(0.0, 100 * lo):.1f}, {min(100.0, 100 * hi):.1f}]"


def md_counts(d: Data) -> str:
    names = np.unique(d.cols["outcome"])
    lines = ["| L̂ | runs | " + " | ".join(names) + " |", "|---|---:|" + "---:|" * len(names)]
    for choice in d.levels("interaction"):
        m = d.cols["interaction"] == choice
        cells = [str(int((d.cols["outcome"][m] == o).sum())) for o in names]
        lines.append(f"| {choice} | {int(m.sum())} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def md_convergence(d: Data) -> str:
    rows = convergence_table(d)
    choices = d.levels("interaction")
    lines = ["| depth error | " + " | ".join(f"{c.upper()}: P(converged) [95 %]" for c in choices)
             + " |", "|---:|" + "---|" * len(choices)]  # fmt: skip
    for rho in d.levels("depth_error"):
        cells = [next(_pct(q["k"], q["n"]) for q in rows if q["choice"] == c and q["rho"] == rho)
                 for c in choices]  # fmt: skip
        lines.append(f"| {rho:g} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def md_confusion(d: Data) -> str:
    """Local prediction vs outcome for the near-goal runs, both error directions."""
    names = " | ".join(o.replace("_", " ") for o in CONFUSION_OUTCOMES)
    lines = [
        f"| L̂ | predicted | runs | {names} | other | predicted stable, did not converge | "
        "predicted unstable, converged |",
        "|---|---|---:|" + "---:|" * (len(CONFUSION_OUTCOMES) + 1) + "---|---|",
    ]
    for choice in d.levels("interaction"):
        c = confusion(d, choice)
        for pred in ("stable", "unstable"):
            n = sum(v for (p, _), v in c.items() if p == pred)
            if not n:
                continue
            get = [c.get((pred, o), 0) for o in CONFUSION_OUTCOMES]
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
    parts += ["", "## Observed against predicted rate (near-goal runs)", "", md_rates(d)]
    parts += ["", "## The most surprising runs", "", md_surprises(d)]
    parts += ["", "## Figures", ""] + [f"- `{p.name}`" for p in pngs]
    return "\n".join(parts) + "\n"


def headline(datas: list[Data]) -> str:
    """The README's findings: per data set with a varying depth error, the largest ρ at which
    P(converged) ≥ 50 % for each L̂, and the local test's two error rates near the goal."""
    lines = ["| study | runs | L̂ | P(converged) at the smallest / largest error | largest "
             "error level with P ≥ 50 % | predicted stable, not converged (undecided: never "
             "within tolerance, or its horizon beyond the cap) | predicted unstable, "
             "converged | observed rate within ±5 % of the predicted: resolvable / excited runs |",
             "|---|---:|---|---|---:|---|---|---|"]  # fmt: skip
    for d in datas:
        if d.varies("roll_deg"):  # a basin study: its own table (headline_basins)
            continue
        rows = convergence_table(d) if d.varies("depth_error") else []
        for choice in d.levels("interaction"):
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
                f"| {max(ok) if ok else '—'} | {ws}/{ns}{_undecided(d, choice)} | {wu}/{nu} | "
                f"{_rate_cell(d, choice)} |"
            )
    return "\n".join(lines)


def _undecided(d: Data, choice: str) -> str:
    """How many of the predicted-stable near-goal runs of one L̂ that did not converge could
    not be decided within the cap: iteration_cap with a horizon beyond it, or never within
    tolerance at all (a mode too slow to reach it)."""
    if "horizon" not in d.cols:
        return ""
    c = d.cols
    m = near_goal(d) & (c["interaction"] == choice) & (c["pred_stable"] == True)  # noqa: E712
    beyond = c["horizon"].astype(float) > c["cap"].astype(float)
    m &= (c["outcome"] == "iteration_cap") & (beyond | (c["reached_iteration"] < 0))
    return f" ({int(m.sum())} undecided)"


def _has_share(d: Data) -> bool:
    """Whether the rows carry the dominant mode's share (free-camera rows do, Panda rows not)."""
    col = d.cols.get("dominant_share")
    return col is not None and np.isfinite(col.astype(float)).any()


def _rate_cell(d: Data, choice: str) -> str:
    """k/n of the near-goal runs of one L̂ whose observed rate is within the band, among the
    resolvable ones and among those whose start excites the dominant mode (— without rates)."""
    if rate_skip(d) is not None:
        return "—"
    a, m = rate_agreement(d), d.cols["interaction"] == choice
    cells = []
    for key in ("resolvable", "excited") if _has_share(d) else ("resolvable",):
        n = int((a[key] & m).sum())
        k = int((a[key] & m & a["within"]).sum())
        cells.append(f"{k}/{n}" + (f" ({100 * k / n:.1f} %)" if n else ""))
    return " / ".join(cells)


def headline_basins(datas: list[Data]) -> str:
    """For data sets over the start roll: the share of the start grid that converges per L̂
    and depth error, and the median largest retreat (mm) at the desired distance."""
    lines = ["| study | L̂ | depth error | starts | P(converged) over the start grid | median "
             "retreat at roll 0° / 90° / 180° (mm) |", "|---|---|---:|---:|---|---|"]  # fmt: skip
    for d in datas:
        if not d.varies("roll_deg"):
            continue
        ratios = np.array(d.levels("distance_ratio"))
        at = d.cols["distance_ratio"] == float(ratios[np.argmin(np.abs(ratios - 1.0))])
        for choice in d.levels("interaction"):
            for rho in d.levels("depth_error"):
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


def _run_cells(d: Data, i: int) -> str:
    c = d.cols
    return (f"| {int(c['run'][i])} | {c['interaction'][i]} | {float(c['depth_error'][i]):g} | "
            f"{c['outcome'][i]} ({_num(c['outcome_iteration'][i])}) |")  # fmt: skip


def _num(v, fmt: str = "d") -> str:
    try:
        v = float(v)
    except (TypeError, ValueError):
        return "—"
    if not np.isfinite(v):
        return "—"
    return f"{int(v)}" if fmt == "d" else format(v, fmt)


def md_surprises(d: Data, k: int = 10) -> str:
    """The near-goal runs whose outcome contradicts the local prediction (the most confident
    prediction first) and the largest retreats, each with the command that replays it."""
    out = []
    wrong = disagreements(d)
    head = "| run | L̂ | depth error | outcome (iteration) |"
    if len(wrong):
        out += [
            f"Near-goal runs whose outcome contradicts the local prediction at s*: "
            f"{len(wrong)} (the {min(k, len(wrong))} most confident predictions):",
            "",
            head + " predicted (max Re eig Q) | replay |",
            "|---:|---|---:|---|---:|---|",
        ]
        for i in wrong[:k]:
            pred = "stable" if d.cols["pred_stable"][i] else "unstable"
            out.append(_run_cells(d, i) + f" {pred} ({_num(d.cols['pred_max_real'][i], '.4g')})"
                       f" | `{replay_command(d.folder, int(d.cols['run'][i]))}` |")  # fmt: skip
    else:
        out.append("No near-goal run contradicts the local prediction at s*.")
    far = largest_retreats(d, k)
    if len(far):
        out += ["", f"The {len(far)} largest retreats along the optical axis:", "",
                head + " start roll (°) | retreat (mm) | replay |",
                "|---:|---|---:|---|---:|---:|---|"]  # fmt: skip
        for i in far:
            out.append(_run_cells(d, i) + f" {_num(d.cols['roll_deg'][i], '.4g')} | "
                       f"{_num(d.cols['max_retreat_mm'][i], '.1f')} | "
                       f"`{replay_command(d.folder, int(d.cols['run'][i]))}` |")  # fmt: skip
    return "\n".join(out)


def rate_line(d: Data) -> str:
    """One line: the share of the resolvable near-goal runs whose observed rate is within the
    band of the predicted one (or why there is no rate comparison)."""
    why = rate_skip(d)
    if why is not None:
        return f"Rate comparison skipped: {why}."
    a = rate_agreement(d)
    n, k = int(a["resolvable"].sum()), int((a["resolvable"] & a["within"]).sum())
    none = int((a["resolvable"] & ~np.isfinite(d.cols["obs_rate"].astype(float))).sum())
    ne, ke = int(a["excited"].sum()), int((a["excited"] & a["within"]).sum())
    return (f"Observed rate within ±{100 * RATE_BAND:g} % of the predicted (sampled) rate: "
            f"{k} of {n} near-goal runs whose mode is resolvable (0 < decide_steps ≤ cap, "
            "horizon ≤ cap)"
            + (f", {_pct(k, n)}" if n else "")
            + (f"; {none} of them without a measurable rate" if none else "")
            + f" ({int(a['near'].sum())} near-goal runs in all)"
            + (f"; {ke} of the {ne} of them whose start excites the dominant mode (its "
               f"linearised share of ‖p − p*‖ ≥ {DOMINANT_SHARE:g} where the window begins)"
               + (f", {_pct(ke, ne)}" if ne else "") if _has_share(d) else "")
            + ".")  # fmt: skip


def md_rates(d: Data, k: int = 10) -> str:
    """:func:`rate_line` and the resolvable runs outside the band, with their replay commands."""
    line = rate_line(d)
    if rate_skip(d) is not None:
        return line
    off = rate_agreement(d)["off"]
    if not len(off):
        return line
    out = [line, "", f"Resolvable runs outside the band: {len(off)} (the {min(k, len(off))} "
           "farthest):", "", "| run | L̂ | depth error | outcome (iteration) | predicted rate "
           "(1/s) | observed rate (1/s) | replay |",
           "|---:|---|---:|---|---:|---:|---|"]  # fmt: skip
    for i in off[:k]:
        out.append(_run_cells(d, i) + f" {_num(d.cols['pred_rate_sampled'][i], '.4g')} | "
                   f"{_num(d.cols['obs_rate'][i], '.4g')} | "
                   f"`{replay_command(d.folder, int(d.cols['run'][i]))}` |")  # fmt: skip
    return "\n".join(out)
