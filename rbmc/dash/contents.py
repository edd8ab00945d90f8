"""What a dashboard .rrd holds, read back with rerun's own reader (rerun.chunk.RrdReader): entities
with data per tab, and the blueprint's tab names. Used by the tests and the browser check to tell
an empty tab from a full one without a browser."""

from __future__ import annotations

# Entity roots shown by each tab of rbmc.dash.build.blueprint.
TAB_ROOTS = {"Failures": ("failures", "overview"), "Sweep": ("sweep",), "Caves": ("caves",),
             "Distributions": ("distributions", "samples"), "Rollouts": ("rollouts",)}
# Tabs only some runs have (rbmc.dash.build.ROBUST_TAB: runs with the robust planner), counted only when present.
OPTIONAL_TAB_ROOTS = {"Robust": ("robust",)}


def _data_columns(rb) -> list[str]:
    return [n for n in rb.schema.names if not n.startswith("rerun.") and n != "log_time" and ":" in n]


def entity_rows(path: str) -> dict[str, int]:
    """entity path (leading '/') -> number of logged rows carrying at least one component value."""
    from rerun.chunk import RrdReader

    out: dict[str, int] = {}
    for ch in RrdReader(path).stream().to_chunks():
        rb = ch.to_record_batch()
        cols = _data_columns(rb)
        n = 0
        for row in range(rb.num_rows):
            if any(rb.column(c)[row].is_valid and rb.column(c)[row].as_py() not in (None, [], "") for c in cols):
                n += 1
        if n:
            out[ch.entity_path] = out.get(ch.entity_path, 0) + n
    return out


def tab_entity_counts(path: str) -> dict[str, int]:
    """Tab name -> number of entities under that tab's roots with logged data (0: the tab is empty);
    the optional tabs (OPTIONAL_TAB_ROOTS) only where they have any."""
    rows = entity_rows(path)
    counts = {}
    for tab, roots in (TAB_ROOTS | OPTIONAL_TAB_ROOTS).items():
        n = sum(1 for e in rows if e.strip("/").split("/", 1)[0] in roots)
        if n or tab in TAB_ROOTS:
            counts[tab] = n
    return counts


def blueprint_tabs(path: str) -> list[str]:
    """Display names of the blueprint's containers and views (the tab names among them)."""
    from rerun.chunk import RrdReader

    reader = RrdReader(path)
    names = []
    for bp in reader.blueprints():
        for ch in reader.stream(store=bp).to_chunks():
            rb = ch.to_record_batch()
            for col in ("ContainerBlueprint:display_name", "ViewBlueprint:display_name"):
                if col in rb.schema.names:
                    names += [v[0] for v in rb.column(col).to_pylist() if v]
    return names
