"""An interactive 3-D view of a deployment: one self-contained HTML page (plotly, works offline).

The page shows the targets, the UAVs, the FBS, every UAV-FBS link coloured by
its rate margin (log10 of rate / R_min: below 0 the link misses R_min), every
UAV-target radar link, each UAV's radar range as a circle on the ground (the
ground points within the radar range R_m of a UAV at height H lie within
sqrt(R_m^2 - H^2) of the point below it), and hover text with each UAV's figures.
With a full history it adds the trajectories and a slider over the iterations.
The plotly.js library is embedded, so the page loads nothing from the network.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from .util import atomic_write_text

if TYPE_CHECKING:
    import plotly.graph_objects as go

    from .result import SolveResult

Array = NDArray[np.float64]

#: Marker colours (also used by the browser test to find each kind in a screenshot).
TARGET_COLOUR = (220, 40, 40)
UAV_COLOUR = (30, 100, 214)
FBS_COLOUR = (20, 170, 60)
#: Rate-margin scale for the UAV-FBS links: orange (misses R_min) to purple, no red, blue or green.
MARGIN_SCALE = [[0.0, "rgb(255,140,0)"], [0.5, "rgb(240,200,80)"], [1.0, "rgb(120,40,150)"]]
MARGIN_LIMIT = 2.0  # colour scale spans rate / R_min from 10^-2 to 10^2
_CIRCLE_POINTS = 49
MAX_FRAMES = 60


def _rgb(colour: tuple[int, int, int]) -> str:
    return f"rgb({colour[0]},{colour[1]},{colour[2]})"


def _segments(starts: Array, ends: Array) -> tuple[Array, ...]:
    """x, y, z of line segments joined into one trace (NaN separates them)."""
    gap = np.full_like(starts, np.nan)
    pts = np.stack([starts, ends, gap], axis=1).reshape(-1, 3)
    return pts[:, 0], pts[:, 1], pts[:, 2]


def ground_circles(uavs: Array, radar_range_m: Array) -> tuple[Array, Array, Array]:
    """x, y, z (= 0) of each UAV's radar-range circle on the ground, NaN-separated.

    A UAV whose range is shorter than its height reaches no ground point and gets no circle.
    """
    radius = np.sqrt(np.clip(radar_range_m**2 - uavs[:, 2] ** 2, 0.0, None))
    radius = np.where(radar_range_m > uavs[:, 2], radius, np.nan)
    angle = np.linspace(0.0, 2.0 * np.pi, _CIRCLE_POINTS)
    x = uavs[:, :1] + radius[:, None] * np.cos(angle)
    y = uavs[:, 1:2] + radius[:, None] * np.sin(angle)
    gap = np.full((len(uavs), 1), np.nan)
    x, y = np.hstack([x, gap]).ravel(), np.hstack([y, gap]).ravel()
    return x, y, np.where(np.isnan(x), np.nan, 0.0)


def uav_hover_text(result: SolveResult) -> list[str]:
    """One HTML hover label per UAV with its figures."""
    dep, ev, p = result.deployment, result.evaluation, result.params
    names = result.target_names or tuple(f"target-{k}" for k in range(len(dep.uavs)))
    with np.errstate(divide="ignore"):
        snr_db = 10.0 * np.log10(ev.radar_snr)
    rows = zip(dep.uavs, dep.gamma, snr_db, ev.radar_range_m, ev.target_distance_m, ev.rate_bps, names, strict=True)
    return [
        f"<b>UAV {m}</b> → {name}<br>x {q[0]:.1f} m, y {q[1]:.1f} m, height {q[2]:.1f} m<br>"
        f"γ {g:.3f}<br>radar SNR {s:.2f} dB<br>radar range {r:.1f} m (target at {d:.1f} m)<br>"
        f"rate {rate / 1e6:.4f} Mbit/s ({rate / p.rate_min_bps:.2f} × R_min)"
        for m, (q, g, s, r, d, rate, name) in enumerate(rows)
    ]


def figure(result: SolveResult) -> go.Figure:
    """The plotly figure of :func:`view_html`."""
    import plotly.graph_objects as go

    dep, ev, p = result.deployment, result.evaluation, result.params
    m = len(dep.uavs)
    targets = np.column_stack([dep.targets, np.zeros(m)])
    fbs = np.broadcast_to(dep.fbs, dep.uavs.shape)
    with np.errstate(divide="ignore"):
        margin = np.clip(np.log10(ev.rate_bps / p.rate_min_bps), -MARGIN_LIMIT, MARGIN_LIMIT)
    traces: list[Any] = [_area_trace(result)]
    traces += _history_traces(result)
    cx, cy, cz = ground_circles(dep.uavs, ev.radar_range_m)
    traces.append(_lines(cx, cy, cz, "rgb(150,150,150)", "radar range on the ground", dash="dash"))
    traces.append(_lines(*_segments(dep.uavs, targets), "rgb(120,120,120)", "UAV–target (radar)", dash="dot"))
    lx, ly, lz = _segments(dep.uavs, fbs)
    link_colour = np.repeat(margin, 3)
    traces.append(
        go.Scatter3d(
            x=lx,
            y=ly,
            z=lz,
            mode="lines",
            name="UAV–FBS link (rate margin)",
            hoverinfo="skip",
            line={
                "width": 5,
                "color": link_colour,
                "colorscale": MARGIN_SCALE,
                "cmin": -MARGIN_LIMIT,
                "cmax": MARGIN_LIMIT,
                "colorbar": {"title": {"text": "log10(rate / R_min)"}, "len": 0.6},
            },
        )
    )
    names = result.target_names or tuple(f"target-{k}" for k in range(m))
    traces.append(_markers(targets, TARGET_COLOUR, "targets", "diamond", 7, [f"<b>{n}</b>" for n in names]))
    uav_trace = len(traces)
    traces.append(_markers(dep.uavs, UAV_COLOUR, "UAVs", "circle", 7, uav_hover_text(result)))
    fbs_text = f"<b>FBS</b><br>height {dep.fbs[2]:.1f} m<br>sum rate {ev.rate_total_bps / 1e6:.4f} Mbit/s"
    traces.append(_markers(dep.fbs[None, :], FBS_COLOUR, "FBS", "square", 10, [fbs_text]))
    fig = go.Figure(traces)
    _layout(fig, result)
    _add_slider(fig, result, uav_trace)
    return fig


def _lines(x: Array, y: Array, z: Array, colour: str, name: str, dash: str = "solid") -> Any:
    import plotly.graph_objects as go

    return go.Scatter3d(
        x=x, y=y, z=z, mode="lines", name=name, hoverinfo="skip", line={"color": colour, "width": 3, "dash": dash}
    )


def _markers(points: Array, colour: tuple[int, int, int], name: str, symbol: str, size: int, text: list[str]) -> Any:
    import plotly.graph_objects as go

    return go.Scatter3d(
        x=points[:, 0],
        y=points[:, 1],
        z=points[:, 2],
        mode="markers",
        name=name,
        text=text,
        hovertemplate="%{text}<extra></extra>",
        marker={"color": _rgb(colour), "size": size, "symbol": symbol, "line": {"width": 0}},
    )


def _area_trace(result: SolveResult) -> Any:
    """The area's outline on the ground: the geofence when there is one, else the box."""
    p = result.params
    fence = result.geo.fence_enu() if result.geo is not None else None
    if fence is None:
        fence = np.array(
            [[p.x_min_m, p.y_min_m], [p.x_max_m, p.y_min_m], [p.x_max_m, p.y_max_m], [p.x_min_m, p.y_max_m]]
        )
    ring = np.vstack([fence, fence[:1]])
    return _lines(ring[:, 0], ring[:, 1], np.zeros(len(ring)), "rgb(60,60,60)", "area")


def _history_traces(result: SolveResult) -> list[Any]:
    """UAV and FBS trajectories when the history holds positions."""
    h = result.history
    if h.mode != "full" or len(h.uavs) < 2:
        return []
    path = np.stack(h.uavs, axis=1)  # (M, T+1, 3)
    gap = np.full((path.shape[0], 1, 3), np.nan)
    pts = np.concatenate([path, gap], axis=1).reshape(-1, 3)
    fbs = np.stack(h.fbs)
    return [
        _lines(pts[:, 0], pts[:, 1], pts[:, 2], "rgb(160,170,230)", "UAV trajectories"),
        _lines(fbs[:, 0], fbs[:, 1], fbs[:, 2], "rgb(150,210,160)", "FBS trajectory"),
    ]


def _layout(fig: go.Figure, result: SolveResult) -> None:
    p = result.params
    span_x, span_y = p.x_max_m - p.x_min_m, p.y_max_m - p.y_min_m
    big = max(span_x, span_y)
    where = ""
    if result.geo is not None:
        where = f", origin {result.geo.lat_deg:.6f}°, {result.geo.lon_deg:.6f}° (x east, y north)"
    fig.update_layout(
        title={"text": f"{result.method}: η_t {result.eta_total_db:.2f} dB, feasible {result.feasible}{where}"},
        height=760,
        margin={"l": 0, "r": 0, "t": 50, "b": 0},
        legend={"x": 0.0, "y": 0.95},
        scene={
            "xaxis": {"title": {"text": "x east [m]"}, "range": [p.x_min_m, p.x_max_m]},
            "yaxis": {"title": {"text": "y north [m]"}, "range": [p.y_min_m, p.y_max_m]},
            "zaxis": {"title": {"text": "height [m]"}, "range": [0.0, p.h_max_m * 1.05]},
            "aspectmode": "manual",
            "aspectratio": {"x": span_x / big, "y": span_y / big, "z": 0.45},
        },
    )


def _add_slider(fig: go.Figure, result: SolveResult, uav_trace: int) -> None:
    """Frames over (at most :data:`MAX_FRAMES`) recorded iterations, moving the UAV and FBS markers."""
    import plotly.graph_objects as go

    h = result.history
    if h.mode != "full" or len(h.uavs) < 2:
        return
    steps = np.unique(np.linspace(0, len(h.uavs) - 1, min(MAX_FRAMES, len(h.uavs))).round().astype(int))
    frames = []
    for k in steps.tolist():
        uavs, fbs = h.uavs[k], h.fbs[k]
        frames.append(
            go.Frame(
                name=str(k),
                traces=[uav_trace, uav_trace + 1],
                data=[
                    go.Scatter3d(x=uavs[:, 0], y=uavs[:, 1], z=uavs[:, 2]),
                    go.Scatter3d(x=[fbs[0]], y=[fbs[1]], z=[fbs[2]]),
                ],
            )
        )
    fig.frames = frames
    animate = {"mode": "immediate", "frame": {"duration": 0, "redraw": True}, "transition": {"duration": 0}}
    fig.update_layout(
        sliders=[
            {
                "active": len(steps) - 1,
                "currentvalue": {"prefix": "iteration "},
                "pad": {"t": 10},
                "steps": [{"label": str(k), "method": "animate", "args": [[str(k)], animate]} for k in steps.tolist()],
            }
        ]
    )


def view_html(result: SolveResult) -> str:
    """The page as HTML text, with plotly.js embedded (no network access)."""
    return figure(result).to_html(
        include_plotlyjs=True,
        full_html=True,
        include_mathjax=False,
        auto_play=False,  # open on the final deployment; the slider replays the iterations
        config={"displaylogo": False},
    )


def write_view(result: SolveResult, path: str | Path | None = None) -> str:
    """:func:`view_html`, also written atomically to ``path`` when given."""
    html = view_html(result)
    if path is not None:
        atomic_write_text(Path(path), html)
    return html


__all__ = ["FBS_COLOUR", "TARGET_COLOUR", "UAV_COLOUR", "figure", "ground_circles", "view_html", "write_view"]
