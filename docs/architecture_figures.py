"""Render the diagram pictures of docs/architecture.md from the diagrams' own Graphviz.

    .venv/bin/python docs/architecture_figures.py      # writes docs/images/*.svg and *.png

Needs Graphviz's ``dot`` (Debian package ``graphviz``).  The pictures are committed; rerun
this after changing the builders.
"""
from __future__ import annotations

import subprocess
from pathlib import Path

from magdrake import build_simulation, load_scenario

OUT = Path(__file__).resolve().parent / "images"


def render(dot_text: str, stem: str) -> None:
    OUT.mkdir(exist_ok=True)
    (OUT / f"{stem}.dot").write_text(dot_text)
    for fmt in ("svg", "png"):
        subprocess.run(["dot", f"-T{fmt}", "-Gdpi=70", "-o", str(OUT / f"{stem}.{fmt}"), str(OUT / f"{stem}.dot")],
                       check=True)
    (OUT / f"{stem}.dot").unlink()
    print(f"wrote {OUT / stem}.svg/.png")


def main() -> None:
    # the whole diagram of a capsule levitated by coils: the station (collapsed) and its loop
    sim = build_simulation(load_scenario("capsule_em_hover"), None)
    render(sim.diagram.GetGraphvizString(max_depth=1), "diagram_capsule_em_hover")
    # inside a station: arms, sensors, wrench, plant
    sim = build_simulation(load_scenario("case3_dual_arm_tracking"), None)
    render(sim.station.diagram.GetGraphvizString(max_depth=1), "station_case3_dual_arm_tracking")


if __name__ == "__main__":
    main()
