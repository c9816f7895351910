"""The look of every recording: the one default blueprint (both worlds, with or without an
estimation phase), the series' names, colours and widths, the eigenvalue plot's range and
colours, how a depth bound is drawn, and the wrist image's annotation context (class ids of
s*, s and the trails).
"""

from __future__ import annotations

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from scenarios.core import palette as fg

DESIRED, CURRENT_CLASS, TRAIL = 1, 2, 3  # class ids of the wrist image's annotation context
TRAIL_COLOUR = (240, 150, 220)
ESTIMATION_DEPTH = "plots/estimation/depth"  # /estimate, /low, /high, /true: per point, m
ESTIMATION_CERTIFICATE = "plots/estimation/certificate"  # /margin, /worst_bound
BOUND_DRAW_MAX = 0.5  # relative depth bounds b are drawn clipped to this (< 1)


def certified_interval(z_hat, bounds) -> tuple[np.ndarray, np.ndarray]:
    """The interval of the true depths z (m) certified by relative bounds b on |ẑ/z − 1|:
    z ∈ [ẑ/(1 + b), ẑ/(1 − b)], with b clipped to :data:`BOUND_DRAW_MAX` for drawing (a
    bound ≥ 1 certifies nothing above ẑ)."""
    z = np.asarray(z_hat, float)
    b = np.minimum(np.asarray(bounds, float), BOUND_DRAW_MAX)
    return z / (1 + b), z / (1 - b)


def annotation_context() -> rr.AnnotationContext:
    """The wrist image's classes: 1 desired s* (green), 2 current s (magenta), 3 trail of s."""
    return rr.AnnotationContext(
        [
            rr.AnnotationInfo(id=DESIRED, label="desired s*", color=fg.rgb(fg.STABLE)),
            rr.AnnotationInfo(id=CURRENT_CLASS, label="current s", color=fg.rgb(fg.CURRENT)),
            rr.AnnotationInfo(id=TRAIL, label="trail of s", color=TRAIL_COLOUR),
        ]
    )


def eigen_range(eigenvalues) -> tuple[float, float]:
    """The y range of the eigenvalue plot: symmetric about 0, 1.6 × the |Re λ| nearest 0 (the
    eigenvalue that decides stability stays in view, well clear of the zero line)."""
    re = np.abs(np.real(np.asarray(eigenvalues)))
    r = 1.6 * float(re.min()) if re.size else 1.0
    return -max(r, 1e-3), max(r, 1e-3)


def eigen_colours(eigenvalues) -> list[tuple[int, int, int]]:
    """Red for Re λ > 0 (unstable), shades of blue for the others."""
    blues = [(31, 119, 180), (70, 140, 200), (110, 160, 215), (60, 90, 160), (90, 120, 190)]
    return [
        fg.rgb(fg.UNSTABLE) if float(np.real(lam)) > 0 else blues[k % len(blues)]
        for k, lam in enumerate(np.asarray(eigenvalues).ravel())
    ]


# --- the one default layout ---------------------------------------------------------------------
def series_view(
    name: str, origin: str, legend: bool = False, axis=None, visible=None
) -> rrb.TimeSeriesView:
    """A time-series view of ``origin`` (and its children), legend off unless ``legend``, y range
    ``axis`` (unlocked zoom); ``visible``: which series of that one entity it shows."""
    overrides = None
    if visible is not None:
        overrides = {origin: rr.SeriesLines.from_fields(visible_series=list(visible))}
    return rrb.TimeSeriesView(
        name=name,
        origin=origin,
        contents="$origin" if visible is not None else "$origin/**",
        plot_legend=rrb.PlotLegend(corner=rrb.Corner2D.RightTop, visible=legend),
        axis_y=None if axis is None else rrb.ScalarAxis(range=axis, zoom_lock=False),
        overrides=overrides,
    )


def event_columns() -> rrb.TextLogColumns:
    """step, level and text (no entity path: every event is under ``events``)."""
    from rerun.blueprint.encodings import TextLogColumn, TextLogColumnKind, TimelineColumn

    return rrb.TextLogColumns(
        timeline_columns=[TimelineColumn("step"), TimelineColumn("sim_time", visible=False)],
        text_log_columns=[
            TextLogColumn(TextLogColumnKind.EntityPath, visible=False),
            TextLogColumn(TextLogColumnKind.LogLevel),
            TextLogColumn(TextLogColumnKind.Body),
        ],
    )


def eye(world: str) -> rrb.EyeControls3D:
    """The 3-D view's opening eye (m): the Panda's lab from the front left, or the free
    camera's world (the desired camera frame) from behind the start."""
    if world == "panda":  # from the front left, the arm and the target both in view
        return rrb.EyeControls3D(
            position=(0.35, -1.55, 1.05), look_target=(0.6, 0.0, 0.3), eye_up=(0.0, 0.0, 1.0)
        )
    # free camera: the world is the desired camera frame (x right, y down, z forward)
    return rrb.EyeControls3D(
        position=(-0.75, -0.6, -0.35), look_target=(0.0, 0.0, 0.5), eye_up=(0.0, -1.0, 0.0)
    )


def blueprint(world: str = "panda", eigenvalues=None, estimation: bool = False) -> rrb.Blueprint:
    """The one default layout of both worlds: wrist image | 3-D scene | summary and events on
    top, a grid of plots below (4 columns); side panels collapsed, legends off where the view's
    name explains the colours (x y z: blue orange purple, as in the figures). ``estimation``:
    the run has an estimation phase, two more plots (the depth estimates with their certified
    intervals and the truth; the certificate's margin against the worst bound) at the end of
    the grid, which gets 5 columns (still two rows), and the eigenvalue plot is not zoomed (it
    shows the guess's prediction, then the certified one's); otherwise the layout is
    unchanged."""
    plots = [
        series_view("log10 ‖s − s*‖ (px): total dark, points thin", "plots/feature_error_log10"),
        series_view(
            "Re eig(Q) at s*: the guess, then the certified ẑ* (red > 0: unstable)"
            if estimation
            else "Re eig(Q) at s*, zoomed on 0 (red > 0: unstable)",
            "plots/prediction",
            # an estimation run shows two predictions (the guess's and the certified one's):
            # the whole range, not the zoom on the first one's eigenvalue nearest 0
            axis=None if eigenvalues is None or estimation else eigen_range(eigenvalues),
        ),
        series_view("camera position error t (mm)", "plots/pose_error/translation", True),
        series_view("camera rotation error θu (deg)", "plots/pose_error/rotation", True),
        series_view(
            "camera twist ν (mm/s): x y z blue orange purple",
            "plots/twist",
            visible=[True] * 3 + [False] * 3,
        ),
        series_view(
            "camera twist ω (deg/s): x y z blue orange purple",
            "plots/twist",
            visible=[False] * 3 + [True] * 3,
        ),
        series_view("‖s − s*‖ (px), linear", "plots/feature_error"),
    ]
    if world == "panda":
        plots.insert(6, series_view("joint velocities q̇1…q̇7 (deg/s)", "plots/joint_velocity"))
    if estimation:
        plots += [
            series_view(
                "depth ẑᵢ (m): estimate, certified interval thin, truth ×", ESTIMATION_DEPTH
            ),
            series_view(
                "certificate: worst bound max bᵢ (red) < margin (green) ⇒ certified",
                ESTIMATION_CERTIFICATE,
            ),
        ]
    scene = "3-D: camera (magenta), desired camera (green ghost)"
    return rrb.Blueprint(
        rrb.Vertical(
            rrb.Horizontal(
                rrb.Spatial2DView(
                    name="wrist camera: s* green (1…n), s magenta, trails",
                    origin="world/camera/image",
                ),
                rrb.Spatial3DView(name=scene, origin="world", eye_controls=eye(world)),
                rrb.Vertical(
                    rrb.TextDocumentView(name="prediction → outcome", origin="summary"),
                    rrb.TextLogView(name="events", origin="events", columns=event_columns()),
                    row_shares=[3, 2],
                ),
                column_shares=[3, 4, 4],
            ),
            rrb.Grid(*plots, grid_columns=5 if estimation else 4),
            row_shares=[5, 4],
        ),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="collapsed", timeline="step"),
        collapse_panels=True,
    )


def series_styles(n: int, joints: int = 0, eigenvalues=None, estimation: bool = False) -> dict:
    """entity → its static series style (names, colours, widths in ui points) for ``n`` points,
    ``joints`` arm joints (0: the free camera), the real parts of the predicted eigenvalues of
    Q (None: no prediction plot) and, with ``estimation``, the depth estimates (per point: the
    estimate thick, its certified interval thin, the truth as crosses) and the certificate."""
    pts = [fg.rgb(fg.POINTS[i % len(fg.POINTS)]) for i in range(n)]
    xyz = [fg.rgb(c) for c in fg.XYZ]
    dark = fg.rgb(fg.NEUTRAL)
    numbers = [f"{i + 1}" for i in range(n)]
    styles = {
        "plots/feature_error_log10/norm": (["‖s − s*‖"], [dark], [3.0]),
        "plots/feature_error_log10/points": (numbers, pts, [1.0] * n),
        "plots/feature_error/norm": (["‖s − s*‖"], [dark], [3.0]),
        "plots/feature_error/points": (numbers, pts, [1.0] * n),
        "plots/twist": (["ν_x", "ν_y", "ν_z", "ω_x", "ω_y", "ω_z"], xyz + xyz, [1.5] * 6),
        "plots/pose_error/translation": (["t_x", "t_y", "t_z"], xyz, [1.5] * 3),
        "plots/pose_error/rotation": (["θu_x", "θu_y", "θu_z"], xyz, [1.5] * 3),
    }
    if joints:
        names = [f"q̇{k + 1}" for k in range(joints)]
        styles["plots/joint_velocity"] = (
            names,
            pts[:joints] if joints <= n else None,
            [1.5] * joints,
        )
    if eigenvalues is not None:
        eig = np.asarray(eigenvalues, float)
        names = [f"Re λ{k + 1} = {v:+.4f}" for k, v in enumerate(eig)] + ["0"]
        widths = [3.0 if v > 0 else 1.5 for v in eig] + [1.0]
        styles["plots/prediction"] = (names, [*eigen_colours(eig), (120, 120, 120)], widths)
    if estimation:
        styles[f"{ESTIMATION_DEPTH}/estimate"] = ([f"ẑ{i}" for i in numbers], pts, [2.5] * n)
        styles[f"{ESTIMATION_DEPTH}/low"] = ([f"ẑ{i}/(1 + b{i})" for i in numbers], pts, [0.75] * n)
        styles[f"{ESTIMATION_DEPTH}/high"] = (
            [f"ẑ{i}/(1 − b{i})" for i in numbers],
            pts,
            [0.75] * n,
        )
        styles[f"{ESTIMATION_CERTIFICATE}/margin"] = (["margin"], [fg.rgb(fg.STABLE)], [2.0])
        styles[f"{ESTIMATION_CERTIFICATE}/worst_bound"] = (
            ["worst bound"],
            [fg.rgb(fg.UNSTABLE)],
            [2.0],
        )
    out = {
        ent: rr.SeriesLines(names=names, colors=colours, widths=widths)
        for ent, (names, colours, widths) in styles.items()
    }
    if estimation:
        out[f"{ESTIMATION_DEPTH}/true"] = rr.SeriesPoints(
            names=[f"z{i} (true)" for i in numbers],
            colors=pts,
            markers=["cross"] * n,
            marker_sizes=[4.0] * n,
        )
    return out
