"""The outputs of an operation: operation.json, coverage.png, operation.html, one QGC plan per sortie.

Everything is built in memory first and written only when all of it is
ready, each file atomically (a failed run leaves no half-written folder).
"""

from __future__ import annotations

import io
import json
from pathlib import Path
from typing import Any

import numpy as np

from ..core.errors import InputError
from ..core.util import atomic_write_bytes, atomic_write_text
from ..flight.mission import SCHEMA as MISSION_SCHEMA
from ..flight.planner import mission_geofence
from ..operations.operation import Operation, check_operation
from .plans import mission_plans

#: Frames of the map's time slider (at most).
MAX_FRAMES = 120
SERVED_COLOUR = "rgb(20,170,60)"
WAITING_COLOUR = "rgb(220,40,40)"


def coverage_png(op: Operation) -> bytes:
    """Known and served victims over time, with the events marked (PNG bytes)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = np.array([s["t_s"] for s in op.samples]) / 60
    known = np.array([len(s["known"]) for s in op.samples])
    served = np.array([len(s["served"]) for s in op.samples])
    fig, ax = plt.subplots(figsize=(9, 4), dpi=110)
    ax.step(t, known, where="post", color="0.3", label="known victims")
    ax.step(t, served, where="post", color="C2", label="served victims")
    ax.fill_between(t, served, known, step="post", color="C3", alpha=0.25, label="waiting")
    marks = {"victim": ("C0", "victim found"), "rescued": ("C1", "rescued"), "vehicle_fault": ("C3", "vehicle fault")}
    seen = set()
    for e in op.simulation.events:
        colour, label = marks[e.kind]
        ax.axvline(e.time_s / 60, color=colour, lw=0.8, ls="--", label=None if e.kind in seen else label)
        seen.add(e.kind)
    s = op.summary
    ax.set_title(
        f"served fraction {s['served_fraction']:.3f}, longest wait {s['max_wait_s']:.0f} s, "
        f"fleet {s['fleet_uav']} UAV + {s['fleet_fbs']} FBS, {s['sorties']} sorties"
    )
    ax.set_xlabel("time [min]")
    ax.set_ylabel("victims")
    ax.set_ylim(0, max(1, known.max()) + 1)
    ax.legend(loc="lower right", fontsize=8, ncol=2)
    ax.grid(alpha=0.3)
    buf = io.BytesIO()
    fig.tight_layout()
    fig.savefig(buf, format="png")
    plt.close(fig)
    return buf.getvalue()


def _positions(doc: dict[str, Any], t: float) -> tuple[list[dict[str, Any]], list[list[float]]]:
    """Airborne vehicles at ``t`` [s]: their entries and positions."""
    out, pos = [], []
    for s in doc["sorties"]:
        w = np.array(s["waypoints"])
        if w[0, 0] <= t < w[-1, 0]:
            out.append(s)
            pos.append([float(np.interp(t, w[:, 0], w[:, k])) for k in (1, 2, 3)])
    return out, pos


def operation_html(op: Operation) -> str:
    """An offline map of the operation with a time slider (plotly embedded, as the deployment view)."""
    import plotly.graph_objects as go

    doc = op.to_dict()
    victims = doc["victims"]
    times = np.unique(np.linspace(0, len(op.samples) - 1, min(MAX_FRAMES, len(op.samples))).round().astype(int))

    def frame_data(k: int) -> list[Any]:
        sample = op.samples[k]
        t = sample["t_s"]
        names = sample["known"]
        colours = [SERVED_COLOUR if n in sample["served"] else WAITING_COLOUR for n in names]
        xs = [victims[n]["x_m"] for n in names]
        ys = [victims[n]["y_m"] for n in names]
        sorties, pos = _positions(doc, t)
        pos_a = np.array(pos).reshape(-1, 3)
        text = [
            f"{s['vehicle']} ({s['target_name'] or 'FBS'}) z={p[2]:.0f} m" for s, p in zip(sorties, pos, strict=True)
        ]
        symbols = ["diamond" if s["role"] == "fbs" else "circle" for s in sorties]
        return [
            go.Scatter(
                x=xs,
                y=ys,
                mode="markers+text",
                text=names,
                textposition="top center",
                marker={"color": colours, "size": 11, "symbol": "x"},
                name="victims (green: served)",
            ),
            go.Scatter(
                x=pos_a[:, 0],
                y=pos_a[:, 1],
                mode="markers",
                text=text,
                hoverinfo="text",
                marker={"color": "rgb(30,100,214)", "size": 9, "symbol": symbols},
                name="vehicles",
            ),
        ]

    paths_x: list[float | None] = []
    paths_y: list[float | None] = []
    for s in doc["sorties"]:
        w = np.array(s["waypoints"])
        paths_x += [*w[:, 1].tolist(), None]
        paths_y += [*w[:, 2].tolist(), None]
    p = doc["params"]
    base = [
        go.Scatter(
            x=paths_x,
            y=paths_y,
            mode="lines",
            line={"color": "rgba(120,120,120,0.25)", "width": 1},
            name="sortie paths",
            hoverinfo="skip",
        ),
        go.Scatter(
            x=[p["x_min_m"], p["x_max_m"], p["x_max_m"], p["x_min_m"], p["x_min_m"]],
            y=[p["y_min_m"], p["y_min_m"], p["y_max_m"], p["y_max_m"], p["y_min_m"]],
            mode="lines",
            line={"color": "black", "width": 1},
            name="area",
            hoverinfo="skip",
        ),
        go.Scatter(
            x=[pad["x_m"] for pad in doc["launch"]],
            y=[pad["y_m"] for pad in doc["launch"]],
            mode="markers",
            marker={"symbol": "square", "size": 10, "color": "black"},
            name="launch pads",
        ),
    ]
    fig = go.Figure(data=base + frame_data(int(times[0])))
    fig.frames = [go.Frame(name=str(k), data=frame_data(int(k)), traces=[3, 4]) for k in times.tolist()]
    animate = {"mode": "immediate", "frame": {"duration": 0, "redraw": False}, "transition": {"duration": 0}}
    fig.update_layout(
        title=f"Operation: {len(doc['sorties'])} sorties, served fraction {op.summary['served_fraction']:.3f}",
        xaxis={"title": "east [m]", "scaleanchor": "y"},
        yaxis={"title": "north [m] (north up)"},
        sliders=[
            {
                "active": 0,
                "currentvalue": {"prefix": "t = ", "suffix": " s"},
                "steps": [
                    {"label": f"{op.samples[k]['t_s']:.0f}", "method": "animate", "args": [[str(k)], animate]}
                    for k in times.tolist()
                ],
            }
        ],
    )
    return fig.to_html(
        include_plotlyjs=True, full_html=True, include_mathjax=False, auto_play=False, config={"displaylogo": False}
    )


def sortie_plans(op: Operation) -> dict[str, str]:
    """One QGroundControl plan per sortie (file name -> JSON text), written by the missions' exporter.

    The sorties become the vehicles of one mission document, named ``sortie-K-AIRFRAME`` in
    takeoff order, so each plan holds the sortie's own path, loiter time and landing. A lost
    sortie's path stops at the fault, so it has no plan; an operation without an origin has none.
    """
    scenario = op.simulation.scenario
    if scenario.geo is None:
        return {}
    doc = op.to_dict()
    names = list(doc["victims"])  # every victim of the operation, so that each UAV's plan points at its own
    index = {name: k for k, name in enumerate(names)}
    vehicles = [
        {**s, "name": f"sortie-{k:03d}-{s['vehicle']}", "target": index.get(s["target_name"])}
        for k, s in enumerate(doc["sorties"])
        if not s["lost"]
    ]
    mission = {
        "schema": MISSION_SCHEMA,
        "vehicles": vehicles,
        "vehicle": doc["vehicle"],
        "fbs_vehicle": doc["fbs_vehicle"],
        "launch": [site.to_dict() for site in scenario.launch],
        "origin": scenario.geo.to_dict()["origin"],
        "geofence": mission_geofence(scenario),
        "targets": [[v["x_m"], v["y_m"], 0.0] for v in doc["victims"].values()],
        "target_names": names,
        "params": doc["params"],
    }
    return mission_plans(mission, "qgc", "px4")


def write_operation(op: Operation, folder: str | Path) -> list[Path]:
    """Write every output into ``folder`` (created) once :func:`check_operation` passes; returns the paths written."""
    doc = op.to_dict()
    problems = check_operation(doc)
    if problems:  # never write an operation that breaks a safety claim
        raise InputError(
            f"the operation is not safe to fly: {problems[0]} ({len(problems)} breach(es))", None, "operation"
        )
    files: dict[str, bytes] = {
        "operation.json": (json.dumps(doc, indent=1) + "\n").encode(),
        "coverage.png": coverage_png(op),
        "operation.html": operation_html(op).encode(),
    }
    plans = sortie_plans(op)
    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for name, data in files.items():
        atomic_write_bytes(out / name, data, sync=False)
        written.append(out / name)
    if plans:
        (out / "plans").mkdir(exist_ok=True)
        for name, text in plans.items():
            atomic_write_text(out / "plans" / name, text, sync=False)
            written.append(out / "plans" / name)
    return written


__all__ = ["coverage_png", "operation_html", "sortie_plans", "write_operation"]
