"""Reading a recording back (tests, screenshots) with Rerun's own reader: the entity paths of an
.rrd file, the rows of one component column by step, and the views of its default blueprint.
"""

from __future__ import annotations

from pathlib import Path

import rerun as rr


def entity_paths(path: Path) -> set[str]:
    """The entity paths stored in an .rrd file, read back with Rerun's own reader."""
    paths: set[str] = set()
    reader = rr.chunk.RrdReader(str(path))
    for chunk in reader.stream():
        paths.add(str(chunk.entity_path))
    return paths


def read_component(path: Path, entity: str, column: str) -> list[tuple[int | None, object]]:
    """(step, value) rows of one component column (e.g. ``"TextLog:text"``) of an entity in
    an .rrd file, by step (static rows, step None, first; ties in file order: the chunks come
    back in the order the stream flushed them, not by step)."""
    rows = []
    for chunk in rr.chunk.RrdReader(str(path)).stream():
        if str(chunk.entity_path) != entity:
            continue
        b = chunk.to_record_batch()
        if column not in b.schema.names:
            continue
        vals = b.column(column).to_pylist()
        steps = b.column("step").to_pylist() if "step" in b.schema.names else [None] * len(vals)
        rows += list(zip(steps, vals))
    return sorted(rows, key=lambda r: -1 if r[0] is None else r[0])


def blueprint_views(path: Path) -> list[tuple[str, str, str]]:
    """The views of an .rrd file's default blueprint as (view class, name, origin), e.g.
    ("TimeSeries", "camera twist ν (mm/s): …", "plots/twist"), sorted (the layout's order is
    not kept); empty if the file has no blueprint."""
    reader = rr.chunk.RrdReader(str(path))
    cols = [
        "ViewBlueprint:class_identifier",
        "ViewBlueprint:display_name",
        "ViewBlueprint:space_origin",
    ]
    views = {}
    for store in reader.blueprints():
        for chunk in reader.stream(store=store):
            b = chunk.to_record_batch()
            if all(c in b.schema.names for c in cols):
                for row in b.select(cols).to_pylist():
                    views[str(chunk.entity_path)] = tuple(str((row[c] or [""])[0]) for c in cols)
    return sorted(views.values())
