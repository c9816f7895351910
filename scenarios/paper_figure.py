"""One figure or claim of the paper on the free-flying camera, by name.

uv run scenarios/paper_figure.py NAME [options]     (NAME --help: its options)
"""

from scenarios.core.commands import dispatch

COMMANDS = {
    "fig1": "scenarios.paper.fig1_planar_maps",
    "fig2": "scenarios.paper.fig2_sufficient_regions",
    "fig3_4": "scenarios.paper.fig3_4_free_camera",
    "layout_search": "scenarios.paper.layout_search",
    "find_layout": "scenarios.paper.find_layout",
    "intrinsics": "scenarios.paper.intrinsics_claim",
}

if __name__ == "__main__":
    raise SystemExit(dispatch(COMMANDS, __doc__))
