"""``isac bodies``: the installed bodies (entry points ``isac_arch.bodies``) and which one the config drives."""

from __future__ import annotations

from rich.table import Table

from .common import JsonOpt, console, get_config, print_json

__all__ = ["bodies_cmd"]


def bodies_cmd(json_: JsonOpt = False) -> None:
    """Every installed body (entry points 'isac_arch.bodies'): joints, tool, surfaces, cameras; * the config's."""
    from ..body import discover_bodies

    chosen = get_config(None, locate=False).body
    described = [{**spec.describe(), "selected": name == chosen} for name, spec in sorted(discover_bodies().items())]
    if json_:
        print_json(described)
        return
    if not described:
        console.print("no body installed (entry-point group 'isac_arch.bodies'): pip install -e sim for the ISAC arm")
        return
    t = Table(title=f"{len(described)} installed bodies (* the one the config drives: --body NAME to choose)")
    for col in ("body", "joints", "tool", "surfaces (size, reach mm)", "cameras", "description"):
        t.add_column(col)
    for d in described:
        surfaces = "\n".join(f"{s['name']}: {s['size_mm'][0]:g} x {s['size_mm'][1]:g}, reach {s['reach_mm']}"
                             for s in d["surfaces"])
        t.add_row(("* " if d["selected"] else "") + d["name"], f"{d['n_joints']}: " + ", ".join(d["joints"]),
                  d["tool"], surfaces, ", ".join(d["cameras"]), d["description"])
    console.print(t)
    if chosen not in {d["name"] for d in described}:
        console.print(f"[red]the config names body {chosen!r}, which is not installed[/]")
