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

from ..core.escape import html_text
from ..core.numeric import Array
from ..core.util import atomic_write_text
from ..scenario.result import SolveResult, register_output
from .georef import mission_area_m

if TYPE_CHECKING:
    import plotly.graph_objects as go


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
    names = [html_text(n) for n in result.target_names or (f"target-{k}" for k in range(len(dep.uavs)))]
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
    names = [html_text(n) for n in result.target_names or (f"target-{k}" for k in range(m))]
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
        title={
            "text": f"{html_text(result.method)}: η_t {result.eta_total_db:.2f} dB, feasible {result.feasible}{where}"
        },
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


# --- a mission: a top-down map with a time slider --------------------------------------

#: Colours of the mission map (launch sites black; paths pale versions of the vehicles' colours).
LAUNCH_COLOUR = (0, 0, 0)
UAV_PATH_COLOUR = "rgb(160,170,230)"
FBS_PATH_COLOUR = "rgb(150,210,160)"
MISSION_FRAMES = 121
#: Trace indices of the moving vehicles in :func:`mission_figure` (the slider's frames update them).
MOVING_TRACES = (6, 7)


def positions_at(waypoints: list[Array], times_s: Array) -> Array:
    """Every vehicle's (x, y, z) at each time, shape (V, F, 3), flying straight between waypoints.

    ``waypoints[v]`` is (K_v, 4) rows of (t_s, x_m, y_m, z_m) with non-decreasing t.
    Before its first waypoint a vehicle is at it (on its pad), after its last at that one.
    """
    width = max(len(w) for w in waypoints)
    padded = np.stack([np.vstack([w, np.repeat(w[-1:], width - len(w), axis=0)]) for w in waypoints])
    t = padded[:, :, 0]  # (V, W)
    idx = np.clip((t[:, None, :] <= times_s[None, :, None]).sum(axis=-1) - 1, 0, width - 2)  # (V, F)
    t0 = np.take_along_axis(t, idx, axis=1)
    t1 = np.take_along_axis(t, idx + 1, axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        frac = np.where(t1 > t0, (times_s[None, :] - t0) / (t1 - t0), 1.0)
    frac = np.clip(frac, 0.0, 1.0)[..., None]
    p0 = np.take_along_axis(padded[:, :, 1:], idx[..., None], axis=1)
    p1 = np.take_along_axis(padded[:, :, 1:], idx[..., None] + 1, axis=1)
    return p0 + frac * (p1 - p0)


def frame_times(mission: dict[str, Any]) -> Array:
    """The slider's times [s]: :data:`MISSION_FRAMES` evenly from 0 to the last touchdown."""
    end = max(float(v["waypoints"][-1][0]) for v in mission["vehicles"])
    return np.linspace(0.0, end, MISSION_FRAMES)


def scale_bar_m(span_m: float) -> float:
    """A round scale-bar length (1, 2 or 5 × 10^k m) near a fifth of ``span_m``."""
    target = max(span_m / 5.0, 1e-9)
    power = 10.0 ** np.floor(np.log10(target))
    return float(max(c * power for c in (1.0, 2.0, 5.0) if c * power <= target))


def mission_figure(mission: dict[str, Any], at_s: float = 0.0) -> go.Figure:
    """A top-down map of a mission (x east, y north, north up), its paths and a time slider.

    The page opens with the vehicles where they are at ``at_s`` [s] (the nearest slider step).
    """
    import plotly.graph_objects as go

    vehicles = mission["vehicles"]
    wps = [np.asarray(v["waypoints"], dtype=float).reshape(-1, 4) for v in vehicles]
    names = [html_text(str(v["name"])) for v in vehicles]
    is_fbs = np.array([v["role"] == "fbs" for v in vehicles])
    area = mission_area_m(mission)
    ring = np.vstack([area, area[:1]])
    targets = np.asarray(mission.get("targets") or np.zeros((0, 3)), dtype=float).reshape(-1, 3)
    target_names = [
        html_text(str(n)) for n in mission.get("target_names") or (f"target-{k}" for k in range(len(targets)))
    ]
    sites = mission["launch"]
    stations = np.array([v["station"] for v in vehicles], dtype=float).reshape(-1, 3)
    times = frame_times(mission)
    where = positions_at(wps, times)  # (V, F, 3)

    def path_trace(mask: Array, colour: str, label: str) -> Any:
        pts = [np.vstack([w[:, 1:3], [[np.nan, np.nan]]]) for w, keep in zip(wps, mask, strict=True) if keep]
        xy = np.vstack(pts) if pts else np.zeros((0, 2))
        return go.Scatter(x=xy[:, 0], y=xy[:, 1], mode="lines", name=label, hoverinfo="skip", line={"color": colour})

    def station_text(k: int) -> str:
        v = vehicles[k]
        target = f" → {html_text(str(v['target_name']))}" if v.get("target_name") else ""
        return (
            f"<b>{names[k]}</b>{target}<br>station height {stations[k, 2]:.1f} m<br>"
            f"on station {float(v['on_station_s']):.0f} s … {float(v['leave_station_s']):.0f} s<br>"
            f"energy {float(v['energy_wh']):.1f} Wh, reserve {float(v['reserve_wh']):.1f} Wh"
        )

    uav, fbs = ~is_fbs, is_fbs
    traces = [
        go.Scatter(x=ring[:, 0], y=ring[:, 1], mode="lines", name="area", line={"color": "rgb(60,60,60)"}),
        path_trace(uav, UAV_PATH_COLOUR, "UAV paths"),
        path_trace(fbs, FBS_PATH_COLOUR, "FBS path"),
        _points2d(targets[:, :2], TARGET_COLOUR, "victims", "diamond", 10, [f"<b>{n}</b>" for n in target_names]),
        _points2d(
            np.array([[float(s["x_m"]), float(s["y_m"])] for s in sites]).reshape(-1, 2),
            LAUNCH_COLOUR,
            "launch sites",
            "triangle-up",
            13,
            [f"<b>{html_text(str(s['name']))}</b><br>{int(s.get('pads', 1))} pads" for s in sites],
        ),
        _points2d(
            stations[:, :2],
            (90, 90, 90),
            "stations",
            "circle-open",
            11,
            [station_text(k) for k in range(len(vehicles))],
        ),
        _moving(where[uav, -1], UAV_COLOUR, "UAVs", "circle", [n for n, f in zip(names, is_fbs, strict=True) if not f]),
        _moving(where[fbs, -1], FBS_COLOUR, "FBS", "square", [n for n, f in zip(names, is_fbs, strict=True) if f]),
    ]
    fig = go.Figure(traces)
    fig.frames = [
        go.Frame(
            name=f"{t:.0f}",
            traces=list(MOVING_TRACES),
            data=[
                # plain lists: plotly would ship numpy arrays as base64 typed arrays, unreadable in the page
                go.Scatter(
                    x=where[uav, k, 0].tolist(), y=where[uav, k, 1].tolist(), customdata=where[uav, k, 2].tolist()
                ),
                go.Scatter(
                    x=where[fbs, k, 0].tolist(), y=where[fbs, k, 1].tolist(), customdata=where[fbs, k, 2].tolist()
                ),
            ],
        )
        for k, t in enumerate(times.tolist())
    ]
    _mission_layout(fig, mission, ring, times, int(np.argmin(np.abs(times - at_s))))
    return fig


def _points2d(xy: Array, colour: tuple[int, int, int], name: str, symbol: str, size: int, text: list[str]) -> Any:
    import plotly.graph_objects as go

    return go.Scatter(
        x=xy[:, 0],
        y=xy[:, 1],
        mode="markers",
        name=name,
        text=text,
        hovertemplate="%{text}<extra></extra>",
        marker={"color": _rgb(colour), "size": size, "symbol": symbol},
    )


def _moving(xyz: Array, colour: tuple[int, int, int], name: str, symbol: str, labels: list[str]) -> Any:
    import plotly.graph_objects as go

    return go.Scatter(
        x=xyz[:, 0],
        y=xyz[:, 1],
        customdata=xyz[:, 2],
        mode="markers+text",
        name=name,
        text=labels,
        textposition="top center",
        hovertemplate="<b>%{text}</b><br>height %{customdata:.1f} m<extra></extra>",
        marker={"color": _rgb(colour), "size": 11, "symbol": symbol, "line": {"width": 0}},
    )


def _mission_layout(fig: go.Figure, mission: dict[str, Any], ring: Array, times: Array, first: int) -> None:
    """North up (equal axes, y north), a north arrow, a scale bar, a title and the time slider."""
    lo, hi = np.nanmin(ring, axis=0), np.nanmax(ring, axis=0)
    span = float(max(hi - lo))
    pad = 0.06 * span
    bar = scale_bar_m(float(hi[0] - lo[0]))
    x0, y0 = float(lo[0]), float(lo[1]) - 0.6 * pad
    summary = mission.get("summary") or {}
    n_uav = sum(v["role"] != "fbs" for v in mission["vehicles"])
    origin = mission.get("origin")
    where = f", origin {origin['lat_deg']:.6f}°, {origin['lon_deg']:.6f}°" if origin else ""
    full = summary.get("time_to_full_service_s")
    full_text = f"; full service at {float(full):.0f} s" if full is not None else ""
    title = f"uavjrc mission: {n_uav} UAVs + FBS from {len(mission['launch'])} site(s){full_text}{where}"
    animate = {"mode": "immediate", "frame": {"duration": 0, "redraw": False}, "transition": {"duration": 0}}
    fig.update_layout(
        title={"text": title},
        height=800,
        margin={"l": 60, "r": 20, "t": 60, "b": 40},
        plot_bgcolor="white",
        xaxis={"title": {"text": "x east [m]"}, "range": [lo[0] - pad, hi[0] + pad], "showgrid": False},
        yaxis={
            "title": {"text": "y north [m]"},
            "range": [lo[1] - pad, hi[1] + pad],
            "scaleanchor": "x",  # one metre is as long east as north: the map is not stretched
            "scaleratio": 1,
            "showgrid": False,
        },
        legend={"x": 1.0, "y": 0.5, "xanchor": "right"},
        shapes=[{"type": "line", "x0": x0, "x1": x0 + bar, "y0": y0, "y1": y0, "line": {"color": "black", "width": 4}}],
        annotations=[
            {"x": x0 + bar / 2, "y": y0, "text": f"{bar:g} m", "showarrow": False, "yshift": 12},
            {
                "x": 0.97,
                "y": 0.97,
                "xref": "paper",
                "yref": "paper",
                "ax": 0,
                "ay": 60,
                "text": "<b>N</b>",
                "showarrow": True,
                "arrowhead": 2,
                "arrowsize": 1.5,
                "arrowwidth": 3,
                "yshift": 8,
                "font": {"size": 18},
            },
        ],
        sliders=[
            {
                "active": first,
                "currentvalue": {"prefix": "t = ", "suffix": " s"},
                "pad": {"t": 30},
                "x": 0.12,
                "len": 0.88,
                "steps": [
                    {"label": f"{t:.0f}", "method": "animate", "args": [[f"{t:.0f}"], animate]} for t in times.tolist()
                ],
            }
        ],
        updatemenus=[
            {
                "type": "buttons",
                "showactive": False,
                "x": 0.0,
                "y": -0.05,
                "xanchor": "left",
                "yanchor": "top",
                "direction": "left",
                "pad": {"t": 40},
                "buttons": [
                    {
                        "label": "play",
                        "method": "animate",
                        "args": [None, {**animate, "fromcurrent": True, "frame": {"duration": 80, "redraw": False}}],
                    },
                    {"label": "pause", "method": "animate", "args": [[None], animate]},
                ],
            }
        ],
    )
    for trace, shown in zip(MOVING_TRACES, fig.frames[first].data, strict=True):
        fig.data[trace].update(x=shown.x, y=shown.y, customdata=shown.customdata)


def mission_view_html(mission: dict[str, Any], at_s: float = 0.0) -> str:
    """The mission page as HTML text, with plotly.js embedded (no network access); see :func:`mission_figure`."""
    return mission_figure(mission, at_s).to_html(
        include_plotlyjs=True, full_html=True, include_mathjax=False, auto_play=False, config={"displaylogo": False}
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


register_output("view", write_view)

__all__ = [
    "FBS_COLOUR",
    "LAUNCH_COLOUR",
    "MOVING_TRACES",
    "TARGET_COLOUR",
    "UAV_COLOUR",
    "figure",
    "frame_times",
    "ground_circles",
    "mission_figure",
    "mission_view_html",
    "positions_at",
    "scale_bar_m",
    "view_html",
    "write_view",
]
