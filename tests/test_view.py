"""The interactive HTML view: its contents, that it loads nothing from the network, and a real headless Chromium."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest

from uavjrc import Scenario, solve
from uavjrc.cli import main
from uavjrc.formats.view import FBS_COLOUR, MAX_FRAMES, TARGET_COLOUR, UAV_COLOUR, figure, ground_circles

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "victims.geojson"
CHROMIUM_FLAGS = (
    "--headless",
    "--no-sandbox",  # tests run as root in CI
    "--disable-gpu",
    "--enable-unsafe-swiftshader",  # software WebGL for plotly's 3-D scene
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    "--hide-scrollbars",
    "--host-resolver-rules=MAP * ~NOTFOUND",  # any attempt to reach the network fails
    "--window-size=1200,800",
    "--virtual-time-budget=5000",
)


@pytest.fixture(scope="module")
def page(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """r.html made by the README's commands on the shipped example."""
    folder = tmp_path_factory.mktemp("view")
    assert main(["scenario", "import", str(EXAMPLE), "--out", str(folder / "s.toml")]) == 0
    assert main(["solve", str(folder / "s.toml"), "--out", str(folder / "r.json")]) == 0
    assert main(["view", str(folder / "r.json"), "--out", str(folder / "r.html")]) == 0
    return folder / "r.html"


class _Links(HTMLParser):
    """Every URL-valued attribute and every inline script of a page."""

    def __init__(self) -> None:
        super().__init__()
        self.urls: list[tuple[str, str, str]] = []
        self.tags: list[str] = []

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        self.tags.append(tag)
        for name, value in attrs:
            if name in ("src", "href", "srcset", "data", "poster", "action") and value:
                self.urls.append((tag, name, value))


def test_page_embeds_plotly_and_loads_no_external_url(page: Path) -> None:
    html = page.read_text(encoding="utf-8")
    parser = _Links()
    parser.feed(html)
    assert parser.urls == []  # no <script src>, <link href>, <img src>, ... at all
    assert "link" not in parser.tags and "iframe" not in parser.tags
    assert "@import" not in html
    assert len(html) > 3_000_000 and "plotly.js v" in html  # the library itself is inline


def test_figure_shows_every_kind_with_hover_text_and_a_slider(tmp_path: Path) -> None:
    result = solve(Scenario.demo(), "djrc", history="full")
    fig = figure(result)
    by_name = {t.name: t for t in fig.data}
    for name in ("targets", "UAVs", "FBS", "UAV–FBS link (rate margin)", "radar range on the ground"):
        assert name in by_name
    uav = by_name["UAVs"]
    np.testing.assert_array_equal(np.column_stack([uav.x, uav.y, uav.z]), result.uavs)
    assert "γ" in uav.text[0] and "radar SNR" in uav.text[0] and "Mbit/s" in uav.text[0]
    frames = len(result.history.uavs)
    assert len(fig.frames) == min(frames, MAX_FRAMES)
    last = fig.frames[-1].data[0]
    np.testing.assert_array_equal(np.column_stack([last.x, last.y, last.z]), result.history.uavs[-1])
    assert fig.layout.sliders[0].active == len(fig.frames) - 1
    # link colour is log10(rate / R_min), one value per segment end
    link = by_name["UAV–FBS link (rate margin)"]
    expected = np.log10(result.evaluation.rate_bps / result.params.rate_min_bps)
    np.testing.assert_allclose(np.asarray(link.line.color)[::3], np.clip(expected, -2, 2))


def test_ground_circle_radius_is_where_the_radar_range_meets_the_ground() -> None:
    uavs = np.array([[100.0, 200.0, 30.0], [0.0, 0.0, 50.0]])
    x, y, z = ground_circles(uavs, np.array([50.0, 40.0]))  # the second UAV's range stops above the ground
    first = ~np.isnan(x)
    radius = np.hypot(x[first] - 100.0, y[first] - 200.0)
    np.testing.assert_allclose(radius, 40.0)  # sqrt(50^2 - 30^2)
    assert np.all(z[first] == 0) and first.sum() == 49


def _colour_pixels(rgb: np.ndarray, colour: tuple[int, int, int], tolerance: float = 30.0) -> int:
    return int(np.count_nonzero(np.linalg.norm(rgb - np.array(colour), axis=-1) < tolerance))


def _chromium() -> str:
    found = shutil.which("chromium") or shutil.which("chromium-browser")
    if found is None:
        if os.environ.get("CI"):
            pytest.fail("chromium is not installed; .ci/run installs it (apt-get install -y chromium)")
        pytest.skip("chromium is not installed (apt-get install -y chromium)")
    return found


def test_real_headless_chromium_renders_targets_uavs_and_fbs(page: Path, tmp_path: Path) -> None:
    from PIL import Image

    shot = tmp_path / "view.png"
    cmd = [_chromium(), *CHROMIUM_FLAGS, f"--user-data-dir={tmp_path / 'profile'}", f"--screenshot={shot}"]
    subprocess.run([*cmd, page.as_uri()], capture_output=True, timeout=60, check=True)
    rgb = np.asarray(Image.open(shot).convert("RGB"), dtype=float)
    assert rgb.shape == (800, 1200, 3)
    not_white = np.count_nonzero(np.any(rgb < 240, axis=-1)) / (rgb.shape[0] * rgb.shape[1])
    assert not_white > 0.05, "blank page"
    assert len(np.unique(rgb.reshape(-1, 3), axis=0)) > 100
    counts = {name: _colour_pixels(rgb, c) for name, c in (("targets", TARGET_COLOUR), ("UAVs", UAV_COLOUR))}
    counts["FBS"] = _colour_pixels(rgb, FBS_COLOUR)
    assert all(n >= 40 for n in counts.values()), counts
    assert _colour_pixels(rgb, (255, 0, 255)) == 0  # the counter does not match just anything


def test_view_of_a_result_without_origin_and_bad_input(tmp_path: Path, capsys) -> None:
    solve(Scenario.demo(), "djrc").to_json(tmp_path / "r.json")
    assert main(["view", str(tmp_path / "r.json"), "--out", str(tmp_path / "r.html")]) == 0
    assert "x east [m]" in (tmp_path / "r.html").read_text()
    capsys.readouterr()
    (tmp_path / "bad.json").write_text(json.dumps({"uavs": []}))
    assert main(["view", str(tmp_path / "bad.json"), "--out", str(tmp_path / "bad.html")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "bad.json: targets: missing" in err
    assert not (tmp_path / "bad.html").exists()


# --- the mission view: a map with a time slider ----------------------------------------------

#: Injected into a copy of the page: drag the slider's rail at FRACTION like a mouse would, then
#: write what the page shows into <pre id="report"> (read back with --dump-dom).
SLIDER_DRIVER = """
<pre id="report">not run</pre>
<script>
window.addEventListener("load", function () {
  var gd = document.querySelector(".js-plotly-plot");
  function pixels(trace) {
    return Array.from(gd.querySelectorAll(".scatterlayer .trace")[trace].querySelectorAll("path.point"))
      .map(function (p) { return p.getAttribute("transform"); });
  }
  function drive() {
    var rail = gd && gd.querySelector(".slider-rail-touch-rect");
    if (!rail || !gd._fullLayout || pixels(TRACE).length === 0) { setTimeout(drive, 200); return; }  // not drawn yet
    var before = pixels(TRACE);
    var start = gd._fullLayout.sliders[0].active, startX = JSON.stringify(gd._fullData[TRACE].x);
    var box = rail.getBoundingClientRect();
    var at = {bubbles: true, cancelable: true, view: window, clientX: box.left + box.width * FRACTION,
              clientY: box.top + box.height / 2, button: 0, buttons: 1};
    function press() {  // the rail anew each time: plotly may have drawn the slider again
      rail = gd.querySelector(".slider-rail-touch-rect");
      rail.dispatchEvent(new MouseEvent("mousedown", at));
      gd.dispatchEvent(new MouseEvent("mouseup", at));
    }
    function report() {
      document.getElementById("report").textContent = JSON.stringify({
        active: gd._fullLayout.sliders[0].active,
        x: Array.from(gd._fullData[TRACE].x), y: Array.from(gd._fullData[TRACE].y),
        before: before, after: pixels(TRACE),
        label: Array.from(gd.querySelectorAll("text")).map(function (t) { return t.textContent; })
          .find(function (s) { return s.indexOf("t = ") === 0; })
      });
    }
    // until the step under the mouse is drawn and has settled (the markers moved, then stayed for
    // 1.5 s), at most 20 s; a press that plotly took before its slider was ready is pressed again
    var tries = 0, last = "", still = 0;
    function poll() {
      var state = JSON.stringify([gd._fullLayout.sliders[0].active, pixels(TRACE), gd._fullData[TRACE].x]);
      var moved = gd._fullLayout.sliders[0].active !== start && JSON.stringify(gd._fullData[TRACE].x) !== startX
        && JSON.stringify(pixels(TRACE)) !== JSON.stringify(before);
      still = moved && state === last ? still + 1 : 0;
      last = state;
      if (still >= 15 || ++tries > 200) { report(); return; }
      if (!moved && tries % 10 === 0) { press(); }
      setTimeout(poll, 100);
    }
    press();
    setTimeout(poll, 100);
  }
  setTimeout(drive, 500);
});
</script>
"""


@pytest.fixture(scope="module")
def mission_page(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    """m.html made by the README's commands: import, solve, mission, view."""
    folder = tmp_path_factory.mktemp("mission-view")
    assert main(["scenario", "import", str(EXAMPLE), "--out", str(folder / "s.toml")]) == 0
    assert main(["solve", str(folder / "s.toml"), "--out", str(folder / "r.json")]) == 0
    assert main(["mission", str(folder / "r.json"), "--out", str(folder / "m.json")]) == 0
    assert main(["view", str(folder / "m.json"), "--out", str(folder / "m.html")]) == 0
    return folder / "m.html", json.loads((folder / "m.json").read_text())


def _interp(waypoints: list, t: float) -> np.ndarray:
    """(x, y, z) of one vehicle at time t by np.interp per axis (independent of uavjrc.formats.view.positions_at)."""
    w = np.asarray(waypoints)
    return np.array([np.interp(t, w[:, 0], w[:, k]) for k in (1, 2, 3)])


def test_positions_at_interpolates_every_vehicle_like_np_interp() -> None:
    from uavjrc.formats.view import positions_at

    rng = np.random.default_rng(3)
    paths = []
    for n in (2, 5, 9):
        t = np.cumsum(rng.uniform(0.5, 20.0, n)) + rng.uniform(0, 50)
        paths.append(np.column_stack([t, rng.uniform(-500, 500, (n, 3))]))
    times = np.linspace(-10.0, 300.0, 97)
    got = positions_at(paths, times)
    want = np.array([[_interp(p, t) for t in times] for p in paths])
    np.testing.assert_allclose(got, want, atol=1e-9)


def test_mission_page_is_offline_and_shows_sites_paths_arrow_scale_and_title(mission_page) -> None:
    from uavjrc.formats.view import MOVING_TRACES, mission_figure, scale_bar_m

    page, mission = mission_page
    parser = _Links()
    parser.feed(page.read_text(encoding="utf-8"))
    assert parser.urls == [] and "link" not in parser.tags
    fig = mission_figure(mission)
    names = [t.name for t in fig.data]
    for name in ("area", "UAV paths", "FBS path", "victims", "launch sites", "stations", "UAVs", "FBS"):
        assert name in names
    assert [names[k] for k in MOVING_TRACES] == ["UAVs", "FBS"]
    sites = fig.data[names.index("launch sites")]
    assert [sites.x[0], sites.y[0]] == [mission["launch"][0]["x_m"], mission["launch"][0]["y_m"]]
    paths = fig.data[names.index("UAV paths")]
    n_uav = sum(v["role"] == "uav" for v in mission["vehicles"])
    assert int(np.isnan(np.asarray(paths.x, dtype=float)).sum()) == n_uav  # one path each
    assert fig.layout.yaxis.scaleanchor == "x" and fig.layout.yaxis.scaleratio == 1  # north up, not stretched
    assert any(a.text == "<b>N</b>" and a.showarrow and a.ay > 0 for a in fig.layout.annotations)
    bar = fig.layout.shapes[0]
    assert bar.x1 - bar.x0 == scale_bar_m(mission["geofence"]["box_m"][1] - mission["geofence"]["box_m"][0])
    assert any(a.text == f"{bar.x1 - bar.x0:g} m" for a in fig.layout.annotations)
    assert "uavjrc mission" in fig.layout.title.text and f"{n_uav} UAVs" in fig.layout.title.text


def test_scale_bar_is_a_round_length() -> None:
    from uavjrc.formats.view import scale_bar_m

    assert [scale_bar_m(s) for s in (1000.0, 1300.0, 600.0, 49.0, 20_000.0)] == [200.0, 200.0, 100.0, 5.0, 2000.0]


@pytest.mark.slow  # about 30 s of headless Chromium on a loaded machine
def test_real_chromium_drives_the_slider_and_the_vehicles_move(mission_page, tmp_path: Path) -> None:
    from uavjrc.formats.view import MOVING_TRACES, frame_times

    page, mission = mission_page
    fraction = 0.4
    html = page.read_text(encoding="utf-8")
    driver = SLIDER_DRIVER.replace("TRACE", str(MOVING_TRACES[0])).replace("FRACTION", str(fraction))
    driven = tmp_path / "driven.html"
    driven.write_text(html.replace("</body>", driver + "</body>"), encoding="utf-8")
    flags = [f for f in CHROMIUM_FLAGS if not f.startswith("--virtual-time-budget")]
    cmd = [_chromium(), *flags, "--virtual-time-budget=30000", f"--user-data-dir={tmp_path / 'profile'}"]
    proc = subprocess.run(
        [*cmd, "--dump-dom", driven.as_uri()], capture_output=True, text=True, timeout=120, check=True
    )
    parser = _Report()
    parser.feed(proc.stdout)
    assert parser.text.startswith("{"), f"the page did not report: {parser.text!r}"
    report = json.loads(parser.text)
    times = frame_times(mission)
    k = report["active"]
    assert abs(k - fraction * (len(times) - 1)) <= 3  # the step under the mouse, not the first or last
    assert report["label"].strip() == f"t = {times[k]:.0f} s"
    uavs = [v for v in mission["vehicles"] if v["role"] == "uav"]
    want = np.array([_interp(v["waypoints"], times[k]) for v in uavs])
    np.testing.assert_allclose(np.column_stack([report["x"], report["y"]]), want[:, :2], atol=1e-6)
    assert report["after"] != report["before"] and len(report["after"]) == len(uavs)  # the markers moved on screen


class _Report(HTMLParser):
    """The text of <pre id="report"> in a dumped DOM."""

    def __init__(self) -> None:
        super().__init__()
        self.inside = False
        self.text = ""

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        self.inside = tag == "pre" and ("id", "report") in attrs

    def handle_endtag(self, tag: str) -> None:
        self.inside = False

    def handle_data(self, data: str) -> None:
        if self.inside:
            self.text += data


def test_mission_view_shows_markup_in_names_as_text() -> None:
    from clients.hand_mission import hand_mission
    from uavjrc.formats.view import mission_figure

    mission = hand_mission()
    hostile = "<a href='https://attacker.example/'>x</a>"
    mission["target_names"] = [hostile]
    mission["vehicles"][0]["target_name"] = hostile
    mission["launch"][0]["name"] = hostile
    for v in mission["vehicles"]:
        v["launch"] = hostile
    fig = mission_figure(mission)
    texts = [t for trace in fig.data for t in (trace.text or ()) if isinstance(t, str)] + [str(fig.layout.title.text)]
    shown = [t for t in texts if "attacker.example" in t]
    assert len(shown) >= 3  # the victim, the site and the UAV's station
    assert all("<a" not in t and "&lt;a href=&#x27;https://attacker.example/&#x27;&gt;x&lt;/a&gt;" in t for t in shown)
