"""Hostile input and output: the one reader, the one writer, the fence geometry and the channel ranges.

Each command-line case checks the promise of docs/hardening.md: exit status 2, exactly one line
on stderr (``uavjrc: error: SOURCE: FIELD: PROBLEM``), no traceback, and no file written.
"""

from __future__ import annotations

import json
import os
import resource
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from uavjrc import InputError, Scenario
from uavjrc.cli import main
from uavjrc.core.channel import ElevationAngleChannel, make_channel
from uavjrc.core.params import Params
from uavjrc.core.util import atomic_write_text, read_text
from uavjrc.scenario.geo import GeoFrame

T2 = "[[targets]]\nx = 100.0\ny = 200.0\n\n[[targets]]\nx = 600.0\ny = 300.0\n"
ORIGIN = (42.6, 13.3)
EX: dict[str, Any] = {
    "targets": [[100.0, 200.0, 0.0], [600.0, 300.0, 0.0]],
    "uavs": [[130.0, 240.0, 50.0], [600.0, 300.0, 40.0]],
    "gamma": [0.3, 0.5],
    "fbs": [400.0, 500.0, 80.0],
    "origin": {"lat_deg": ORIGIN[0], "lon_deg": ORIGIN[1]},
}
#: A fence well inside the default 1 km box, in local metres.
INNER = [[10.0, 10.0], [990.0, 10.0], [990.0, 990.0], [10.0, 990.0]]


@pytest.fixture
def work(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    monkeypatch.chdir(tmp_path)
    Path("s.toml").write_text(f'name = "t"\n{T2}', encoding="utf-8")
    Path("r.json").write_text(json.dumps(EX), encoding="utf-8")
    Path("t.csv").write_text("lat,lon\n42.6,13.3\n42.601,13.301\n", encoding="utf-8")
    Path("t.geojson").write_text(json.dumps(collection([point(13.3, 42.6)])), encoding="utf-8")
    return tmp_path


def listing(root: Path) -> dict[str, str]:
    """Every entry below ``root`` with its kind and, for files, content: what 'nothing written' compares."""
    out = {}
    for p in sorted(root.rglob("*")):
        kind = "fifo" if p.is_fifo() else "socket" if p.is_socket() else "dir" if p.is_dir() else "file"
        out[str(p.relative_to(root))] = p.read_text(errors="replace") if kind == "file" else kind
    return out


def refused(capsys: pytest.CaptureFixture[str], *args: Any) -> str:
    """Run the CLI in-process and return its one error line, asserting exit 2 and no traceback."""
    code = main([str(a) for a in args])
    err = capsys.readouterr().err
    lines = err.splitlines()
    assert code == 2 and len(lines) == 1 and lines[0].startswith("uavjrc: error: "), (code, err)
    assert "Traceback" not in err
    return lines[0]


def refused_untouched(root: Path, capsys: pytest.CaptureFixture[str], *args: Any) -> str:
    before = listing(root)
    line = refused(capsys, *args)
    assert listing(root) == before  # no output, no temporary file, nothing replaced
    return line


def point(lon: float, lat: float, **props: Any) -> dict[str, Any]:
    return {"type": "Feature", "geometry": {"type": "Point", "coordinates": [lon, lat]}, "properties": props}


def polygon(ring_lonlat: list[list[float]]) -> dict[str, Any]:
    closed = [*ring_lonlat, ring_lonlat[0]]
    return {"type": "Feature", "geometry": {"type": "Polygon", "coordinates": [closed]}, "properties": {}}


def collection(features: list[dict[str, Any]]) -> dict[str, Any]:
    return {"type": "FeatureCollection", "features": features}


def fence_deg(local: list[list[float]]) -> list[list[float]]:
    """Local (x, y) metres around ORIGIN -> [[lat, lon], ...]."""
    return GeoFrame(*ORIGIN).to_geodetic(np.array(local)).tolist()


def make_special(path: Path, kind: str) -> socket.socket | None:
    """Create a FIFO or a bound Unix socket at ``path`` (the socket must stay open while used)."""
    if kind == "fifo":
        os.mkfifo(path)
        return None
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    sock.bind(str(path))
    return sock


# --- the one writer: --out is a regular file or a new name --------------------------------------

#: Every command with a one-file --out; each would otherwise run (and print) normally.
OUT_COMMANDS = {
    "solve": ["solve", "s.toml", "--out"],
    "evaluate": ["evaluate", "r.json", "--out"],
    "scenario-random": ["scenario", "random", "--targets", "2", "--out"],
    "scenario-import-csv": ["scenario", "import", "t.csv", "--out"],
    "export-geojson": ["export", "r.json", "--format", "geojson", "--out"],
    "export-kml": ["export", "r.json", "--format", "kml", "--out"],
    "view": ["view", "r.json", "--out"],
    "compare": ["compare", "s.toml", "--methods", "froc", "--out"],
    "swarm": ["swarm", "s.toml", "--out"],
}


@pytest.mark.parametrize("kind", ["fifo", "socket"])
@pytest.mark.parametrize("command", list(OUT_COMMANDS))
def test_out_that_is_a_fifo_or_socket_is_refused_and_left_alone(
    work: Path, capsys: pytest.CaptureFixture[str], command: str, kind: str
) -> None:
    target = work / f"special-{kind}"
    sock = make_special(target, kind)
    try:
        line = refused_untouched(work, capsys, *OUT_COMMANDS[command], target.name)
    finally:
        if sock is not None:
            sock.close()
    name = "a FIFO (named pipe)" if kind == "fifo" else "a socket"
    assert f"{target.name}: --out: is {name}, not a regular file" in line


def test_out_that_is_a_device_is_refused_before_any_work(work: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # Through a link, so that a writer without the check (running as root) replaces the link, not /dev/null.
    (work / "null.json").symlink_to("/dev/null")
    line = refused_untouched(work, capsys, "solve", "s.toml", "--out", "null.json")
    assert line == (
        "uavjrc: error: null.json: --out: is a character device, not a regular file; give the name of a file to write"
    )
    assert Path("/dev/null").is_char_device()


def test_out_through_a_symlink_to_a_fifo_is_refused(work: Path, capsys: pytest.CaptureFixture[str]) -> None:
    os.mkfifo(work / "pipe")
    (work / "link.json").symlink_to(work / "pipe")
    line = refused_untouched(work, capsys, "evaluate", "r.json", "--out", "link.json")
    assert "link.json: --out: is a FIFO (named pipe)" in line


def test_the_atomic_writer_refuses_a_fifo_from_the_api(work: Path) -> None:
    os.mkfifo(work / "s-out.toml")
    with pytest.raises(InputError, match=r"s-out.toml: is a FIFO \(named pipe\), not a regular file"):
        Scenario.demo().save(work / "s-out.toml")
    with pytest.raises(InputError, match="is a FIFO"):
        atomic_write_text(work / "s-out.toml", "x")
    assert (work / "s-out.toml").is_fifo()
    assert sorted(p.name for p in work.iterdir() if p.name.startswith(".")) == []


def test_the_atomic_writer_still_replaces_a_regular_file(work: Path) -> None:
    (work / "a.txt").write_text("old")
    atomic_write_text(work / "a.txt", "new")
    assert (work / "a.txt").read_text() == "new"


# --- the one reader: bounded, interruptible ------------------------------------------------------


#: The CLI's entry point in a child process, saying "up" on stderr once it runs (the SIGTERM handler is
#: installed right after, before any input is read).
_ANNOUNCED_CLI = "import sys; from uavjrc.cli import main; print('up', file=sys.stderr, flush=True); sys.exit(main())"


def cli_subprocess(
    args: list[str], env: dict[str, str], cwd: Path, *, announce: bool = False, gib: int = 3, **kw: Any
) -> subprocess.Popen[str]:
    """The CLI in a child process capped at ``gib`` GiB of address space (a reader without a bound dies there)."""

    def cap() -> None:
        resource.setrlimit(resource.RLIMIT_AS, (gib * 2**30, gib * 2**30))

    entry = ["-c", _ANNOUNCED_CLI] if announce else ["-m", "uavjrc"]
    return subprocess.Popen(
        [sys.executable, *entry, *args],
        cwd=cwd,
        env={**os.environ, **env},
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=cap,
        **kw,
    )


def test_a_stream_that_never_ends_stops_at_the_input_limit(work: Path) -> None:
    start = time.monotonic()
    proc = cli_subprocess(
        ["export", "/dev/zero", "--format", "geojson", "--out", "z.geojson"], {"UAVJRC_INPUT_LIMIT": "8MiB"}, work
    )
    try:
        _, err = proc.communicate(timeout=120)
    finally:
        proc.kill()
    assert proc.returncode == 2 and len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert err.startswith("uavjrc: error: /dev/zero: is larger than the input limit of 8 MiB"), err
    assert time.monotonic() - start < 60
    assert not (work / "z.geojson").exists()


@pytest.mark.slow  # a few seconds: 256 MiB read, or two reproductions
def test_the_default_input_limit_stops_dev_zero(work: Path) -> None:
    proc = cli_subprocess(["scenario", "check", "/dev/zero"], {}, work)
    try:
        _, err = proc.communicate(timeout=120)
    finally:
        proc.kill()
    assert proc.returncode == 2 and len(err.splitlines()) == 1, err
    assert "/dev/zero: is larger than the input limit of 256 MiB" in err


@pytest.mark.parametrize(
    ("argv", "name"),
    [
        (["solve", "big.toml", "--out", "o.json"], "big.toml"),
        (["evaluate", "big.json", "--out", "o.json"], "big.json"),
        (["view", "big.json", "--out", "o.html"], "big.json"),
        (["scenario", "import", "big.geojson", "--out", "o.toml"], "big.geojson"),
        (["scenario", "import", "big.csv", "--out", "o.toml"], "big.csv"),
    ],
)
def test_a_file_over_the_input_limit_is_refused_by_its_size(
    work: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch, argv: list[str], name: str
) -> None:
    monkeypatch.setenv("UAVJRC_INPUT_LIMIT", "1MiB")
    with open(work / name, "wb") as fh:  # sparse: 3 MiB of size, no data
        fh.truncate(3 * 2**20)
    line = refused_untouched(work, capsys, *argv)
    assert line.startswith(f"uavjrc: error: {name}: is larger than the input limit of 1 MiB (3 MiB)"), line


def test_a_file_at_the_input_limit_is_read(work: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    text = f'name = "t"\n{T2}'
    (work / "exact.toml").write_text(text)
    monkeypatch.setenv("UAVJRC_INPUT_LIMIT", str(len(text)))
    assert read_text(work / "exact.toml") == text
    monkeypatch.setenv("UAVJRC_INPUT_LIMIT", str(len(text) - 1))
    with pytest.raises(InputError, match="is larger than the input limit"):
        read_text(work / "exact.toml")


def test_a_bad_input_limit_is_one_line(work: Path, capsys: pytest.CaptureFixture[str], monkeypatch) -> None:
    monkeypatch.setenv("UAVJRC_INPUT_LIMIT", "lots")
    line = refused(capsys, "scenario", "check", "s.toml")
    assert line == "uavjrc: error: UAVJRC_INPUT_LIMIT: must be a size such as 4GiB or 500M, got 'lots'"


def test_a_scenario_from_a_pipe_is_read(work: Path) -> None:
    proc = cli_subprocess(["scenario", "check", "/dev/stdin"], {}, work, stdin=subprocess.PIPE)
    out, err = proc.communicate(f'name = "piped"\n{T2}', timeout=120)
    assert proc.returncode == 0 and err == "", err
    assert "valid scenario 'piped' with 2 targets" in out


def test_sigterm_ends_an_endless_read_at_once(work: Path) -> None:
    # The limit far away (4 GiB), so that only SIGTERM can end the read of /dev/zero early: a single
    # read() of the whole device never returned to Python to run the handler (35 s and 6 GiB here).
    args = ["export", "/dev/zero", "--format", "geojson", "--out", "z.geojson"]
    proc = cli_subprocess(args, {"UAVJRC_INPUT_LIMIT": "4GiB"}, work, announce=True, gib=6)
    try:
        assert proc.stderr is not None and proc.stderr.readline() == "up\n"
        time.sleep(0.3)
        sent = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=120)
        waited = time.monotonic() - sent
    finally:
        proc.kill()
    assert proc.returncode == 128 + signal.SIGTERM and err == "uavjrc: terminated\n", (proc.returncode, err)
    assert waited < 10.0  # 0.7 s measured under load; one 1 MiB chunk at most before the handler runs
    assert not (work / "z.geojson").exists()


def test_sigterm_ends_a_read_that_waits_for_a_fifo(work: Path) -> None:
    os.mkfifo(work / "in.toml")
    proc = cli_subprocess(["solve", "in.toml", "--out", "o.json"], {}, work)
    deadline, writer = time.monotonic() + 60, None
    while writer is None and time.monotonic() < deadline:
        try:  # succeeds once the reader has the FIFO open; then it waits for data that never comes
            writer = os.open(work / "in.toml", os.O_WRONLY | os.O_NONBLOCK)
        except OSError:
            time.sleep(0.05)
    assert writer is not None
    try:
        os.write(writer, b'name = "half a scenario"\n')
        time.sleep(0.5)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
    finally:
        os.close(writer)
    assert proc.returncode == 128 + signal.SIGTERM and err == "uavjrc: terminated\n", err
    assert not (work / "o.json").exists()


# --- CSV columns ---------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("header", "first", "second", "column"),
    [("lat,lon,lat", 1, 3, "lat"), ("lat,lon, LON", 2, 3, "lon"), ("lat,lon,weight,Weight", 3, 4, "weight")],
)
def test_a_duplicated_csv_column_is_refused(
    work: Path, capsys: pytest.CaptureFixture[str], header: str, first: int, second: int, column: str
) -> None:
    cells = ",".join(["42.6", "13.3", "1", "2"][: header.count(",") + 1])
    (work / "dup.csv").write_text(f"{header}\n{cells}\n")
    line = refused_untouched(work, capsys, "scenario", "import", "dup.csv", "--out", "o.toml")
    assert line == (
        f"uavjrc: error: dup.csv: header: column {column!r} appears twice in the header "
        f"(columns {first} and {second}); keep one"
    )


def test_a_csv_row_with_more_cells_than_columns_is_refused(work: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (work / "wide.csv").write_text("lat,lon\n42.6,13.3\n42.601,13.301,5\n")
    line = refused_untouched(work, capsys, "scenario", "import", "wide.csv", "--out", "o.toml")
    assert line == "uavjrc: error: wide.csv: row 3: has 3 cells for 2 columns in the header"


def test_trailing_empty_csv_columns_are_still_accepted(work: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (work / "trail.csv").write_text("lat,lon,,\n42.6,13.3,,\n42.601,13.301,,\n")
    assert main(["scenario", "import", "trail.csv", "--out", "o.toml"]) == 0
    assert "2 targets" in capsys.readouterr().out


# --- target_names at the one result reader -------------------------------------------------------


@pytest.mark.parametrize("names", [["only one"], ["a", "b", "c"], []])
@pytest.mark.parametrize(
    "argv",
    [
        ["evaluate", "n.json", "--out", "o.json"],
        ["export", "n.json", "--format", "geojson", "--out", "o.geojson"],
        ["export", "n.json", "--format", "kml", "--out", "o.kml"],
        ["export", "n.json", "--format", "qgc", "--out", "plans"],
        ["view", "n.json", "--out", "o.html"],
    ],
)
def test_target_names_of_the_wrong_length_are_refused(
    work: Path, capsys: pytest.CaptureFixture[str], argv: list[str], names: list[str]
) -> None:
    (work / "n.json").write_text(json.dumps({**EX, "target_names": names}))
    line = refused_untouched(work, capsys, *argv)
    assert line == (
        f"uavjrc: error: n.json: target_names: holds {len(names)} names for 2 targets; give one name per target"
    )


# --- fence geometry -------------------------------------------------------------------------------

#: (lon, lat) rings around ORIGIN: collinear, a bow tie, a spike that doubles back, a repeated vertex.
_D = 0.004
BAD_RINGS = {
    "zero-area": ([[13.3 - _D, 42.6], [13.3, 42.6], [13.3 + _D, 42.6]], "encloses no area"),
    "bow-tie": (
        [[13.3 - _D, 42.6 - _D], [13.3 + _D, 42.6 + _D], [13.3 + _D, 42.6 - _D], [13.3 - _D, 42.6 + 2 * _D]],
        "crosses itself",
    ),
    "spike": (  # the east edge runs up the origin's meridian past the top corner and back down
        [[13.3 - _D, 42.6 - _D], [13.3, 42.6 - _D], [13.3, 42.6 + 2 * _D], [13.3, 42.6 + _D], [13.3 - _D, 42.6 + _D]],
        "crosses itself: the edge from vertex 1 meets the edge from vertex 2",
    ),
    "repeated-vertex": (
        [[13.3 - _D, 42.6 - _D], [13.3 + _D, 42.6 - _D], [13.3 + _D, 42.6 - _D], [13.3, 42.6 + _D]],
        "vertex 2 repeats vertex 1",
    ),
}


@pytest.mark.parametrize("case", list(BAD_RINGS))
def test_a_degenerate_or_self_intersecting_import_polygon_is_refused(
    work: Path, capsys: pytest.CaptureFixture[str], case: str
) -> None:
    ring, problem = BAD_RINGS[case]
    (work / "bad.geojson").write_text(json.dumps(collection([point(13.3, 42.6), polygon(ring)])))
    line = refused_untouched(work, capsys, "scenario", "import", "bad.geojson", "--out", "o.toml")
    assert line.startswith("uavjrc: error: bad.geojson: features[1].geometry.coordinates[0]"), line
    assert problem in line


def test_a_self_intersecting_fence_in_a_scenario_file_is_refused(
    work: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    ring = [[lat, lon] for lon, lat in BAD_RINGS["bow-tie"][0]]
    origin = f"[origin]\nlat_deg = {ORIGIN[0]}\nlon_deg = {ORIGIN[1]}\n[geofence]\npolygon_deg = {ring}\n"
    (work / "f.toml").write_text(f'name = "t"\n{origin}{T2}')
    line = refused_untouched(work, capsys, "solve", "f.toml", "--out", "o.json")
    assert line.startswith("uavjrc: error: f.toml: geofence.polygon_deg[0]: crosses itself"), line


def test_fence_checks_accept_simple_rings_of_any_shape() -> None:
    rng = np.random.default_rng(3)
    for k in (3, 4, 7, 50, 400):  # star-shaped rings ordered by angle are simple
        angle = np.sort(rng.uniform(0.0, 2 * np.pi, k))
        radius = rng.uniform(100.0, 2000.0, k)
        local = np.column_stack([radius * np.cos(angle), radius * np.sin(angle)])
        frame = GeoFrame(*ORIGIN, GeoFrame(*ORIGIN).to_geodetic(local))
        assert frame.fence_enu() is not None


def _edges_meet(ring: np.ndarray, i: int, j: int) -> bool:
    """Edges i and j of a closed ring meet (within 1 cm): the plain segment test, one pair at a time."""
    (ax, ay), (bx, by) = ring[i], ring[(i + 1) % len(ring)]
    (cx, cy), (dx, dy) = ring[j], ring[(j + 1) % len(ring)]

    def side(px: float, py: float, qx: float, qy: float, rx: float, ry: float) -> int:
        cross = (qx - px) * (ry - py) - (qy - py) * (rx - px)
        return 0 if abs(cross) <= 1e-2 * np.hypot(qx - px, qy - py) else (1 if cross > 0 else -1)

    def on(px: float, py: float, qx: float, qy: float, rx: float, ry: float) -> bool:
        return min(px, qx) - 1e-2 <= rx <= max(px, qx) + 1e-2 and min(py, qy) - 1e-2 <= ry <= max(py, qy) + 1e-2

    s1, s2 = side(cx, cy, dx, dy, ax, ay), side(cx, cy, dx, dy, bx, by)
    s3, s4 = side(ax, ay, bx, by, cx, cy), side(ax, ay, bx, by, dx, dy)
    if s1 * s2 < 0 and s3 * s4 < 0:
        return True
    return (
        (s1 == 0 and on(cx, cy, dx, dy, ax, ay))
        or (s2 == 0 and on(cx, cy, dx, dy, bx, by))
        or (s3 == 0 and on(ax, ay, bx, by, cx, cy))
        or (s4 == 0 and on(ax, ay, bx, by, dx, dy))
    )


def test_the_crossing_sweep_finds_the_pair_a_test_of_every_pair_finds() -> None:
    from uavjrc.scenario.fence import _first_crossing

    rng = np.random.default_rng(7)
    crossed = 0
    for _ in range(200):
        k = int(rng.integers(4, 30))
        ring = rng.uniform(0.0, 100.0, (k, 2))
        if rng.random() < 0.3:  # on a 10 m grid: collinear and touching edges
            ring = np.round(ring / 10.0) * 10.0
        if len(np.unique(ring, axis=0)) < k:
            continue
        pairs = [(i, j) for i in range(k) for j in range(i + 2, k) if not (i == 0 and j == k - 1)]
        expected = next(((i, j) for i, j in pairs if _edges_meet(ring, i, j)), None)
        got = _first_crossing(ring)
        if got is not None and got[1] == (got[0] + 1) % k:
            continue  # a spike: neighbours doubling back, found before the pairs
        assert got == expected, (ring.tolist(), got, expected)
        crossed += expected is not None
    assert crossed > 100  # most random rings cross themselves; the rest are simple


def test_a_ten_thousand_vertex_fence_is_checked_quickly() -> None:
    angle = np.linspace(0.0, 2 * np.pi, 10_000, endpoint=False)
    radius = 1500.0 + 300.0 * np.sin(7 * angle)
    local = np.column_stack([radius * np.cos(angle), radius * np.sin(angle)])
    fence = GeoFrame(*ORIGIN).to_geodetic(local)
    start = time.perf_counter()
    GeoFrame(*ORIGIN, fence)
    assert time.perf_counter() - start < 5.0  # 0.01 s on a loaded machine: the sweep lists O(k) pairs
    local[5000] = local[10]  # now vertex 5000 sits on vertex 10: the ring touches itself
    with pytest.raises(InputError, match=r"crosses itself: the edge from vertex 9 meets the edge from vertex 4999"):
        GeoFrame(*ORIGIN, GeoFrame(*ORIGIN).to_geodetic(local))


def test_a_fence_just_wider_than_the_floor_is_accepted_and_just_narrower_is_refused() -> None:
    from uavjrc.scenario.fence import MIN_FENCE_WIDTH_M

    for width, ok in ((1.01 * MIN_FENCE_WIDTH_M, True), (0.99 * MIN_FENCE_WIDTH_M, False)):
        # a right isosceles triangle of legs L: area L^2 / 2, perimeter (2 + sqrt 2) L, so 2 A / P = L / (2 + sqrt 2)
        leg = width * (2.0 + np.sqrt(2.0))
        fence = GeoFrame(*ORIGIN).to_geodetic(np.array([[0.0, 0.0], [leg, 0.0], [0.0, leg]]))
        if ok:
            GeoFrame(*ORIGIN, fence)
        else:
            with pytest.raises(InputError, match="encloses no area"):
                GeoFrame(*ORIGIN, fence)


@pytest.mark.parametrize(
    "argv",
    [
        ["evaluate", "g.json", "--out", "o.json"],
        ["export", "g.json", "--format", "kml", "--out", "o.kml"],
        ["view", "g.json", "--out", "o.html"],
    ],
)
def test_a_result_geofence_outside_its_box_is_refused(
    work: Path, capsys: pytest.CaptureFixture[str], argv: list[str]
) -> None:
    outside = [[-500.0, 10.0], *INNER[1:]]  # vertex 0 half a kilometre west of x_min = 0
    (work / "g.json").write_text(json.dumps({**EX, "geofence": fence_deg(outside)}))
    line = refused_untouched(work, capsys, *argv)
    assert line.startswith("uavjrc: error: g.json: geofence[0]: vertex at (-500.00, 10.00) m lies outside the area")


def test_a_result_geofence_inside_its_box_exports(work: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # export plans the mission first, so the result's launch site must lie inside the fence too
    site = [{"name": "pad", "x_m": 500.0, "y_m": 500.0, "pads": 1, "alt_amsl_m": 0.0}]
    (work / "g.json").write_text(json.dumps({**EX, "geofence": fence_deg(INNER), "launch": site}))
    assert main(["export", "g.json", "--format", "kml", "--out", "o.kml"]) == 0
    assert (work / "o.kml").is_file()


def test_a_scenario_geofence_outside_its_box_is_refused(work: Path, capsys: pytest.CaptureFixture[str]) -> None:
    ring = fence_deg([[-500.0, 10.0], *INNER[1:]])
    origin = f"[origin]\nlat_deg = {ORIGIN[0]}\nlon_deg = {ORIGIN[1]}\n[geofence]\npolygon_deg = {ring}\n"
    (work / "f.toml").write_text(f'name = "t"\n{origin}{T2}')
    line = refused_untouched(work, capsys, "solve", "f.toml", "--out", "o.json")
    assert line.startswith("uavjrc: error: f.toml: geofence.polygon_deg[0]: vertex at (-500.00, 10.00) m"), line


#: A fence inside the box that leaves out the first target (100, 200).
EAST = [[300.0, 10.0], [990.0, 10.0], [990.0, 990.0], [300.0, 990.0]]


def test_a_result_target_outside_its_geofence_is_refused(work: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (work / "g.json").write_text(json.dumps({**EX, "geofence": fence_deg(EAST)}))
    line = refused_untouched(work, capsys, "export", "g.json", "--format", "geojson", "--out", "o.geojson")
    assert line == "uavjrc: error: g.json: targets[0]: lies outside the geofence (the Polygon that gives the area)"


def test_a_scenario_target_outside_its_geofence_is_refused(work: Path, capsys: pytest.CaptureFixture[str]) -> None:
    origin = f"[origin]\nlat_deg = {ORIGIN[0]}\nlon_deg = {ORIGIN[1]}\n[geofence]\npolygon_deg = {fence_deg(EAST)}\n"
    (work / "f.toml").write_text(f'name = "t"\n{origin}{T2}')
    line = refused_untouched(work, capsys, "solve", "f.toml", "--out", "o.json")
    assert line == "uavjrc: error: f.toml: targets[0]: lies outside the geofence (the Polygon that gives the area)"


@pytest.mark.parametrize("with_fence", [True, False])
def test_a_launch_point_outside_the_fence_gets_a_clear_message(
    work: Path, capsys: pytest.CaptureFixture[str], with_fence: bool
) -> None:
    data = {**EX, "geofence": fence_deg(INNER)} if with_fence else EX
    (work / "g.json").write_text(json.dumps(data))
    lat, lon = fence_deg([[-300.0, 500.0]])[0]  # 310 m west of the fence, 300 m west of the box
    line = refused_untouched(
        work, capsys, "export", "g.json", "--format", "qgc", "--out", "plans", "--launch", f"{lat!r},{lon!r}"
    )
    gap, kind = ("310.0", "geofence") if with_fence else ("300.0", "area [0, 1000] x [0, 1000] m")
    assert line.startswith(f"uavjrc: error: --launch: {lat!r},{lon!r}: the site 'launch-0' at (-300.00, 500.00) m")
    assert f"lies {gap} m outside the {kind}; " in line
    inside = fence_deg([[500.0, 500.0]])[0]
    assert main(["export", "g.json", "--format", "wpl", "--out", "plans", "--launch", ",".join(map(repr, inside))]) == 0


def test_a_polygon_across_the_antimeridian_is_refused(work: Path, capsys: pytest.CaptureFixture[str]) -> None:
    ring = [[179.99, -16.0], [-179.99, -16.0], [-179.99, -16.01], [179.99, -16.01]]
    (work / "fiji.geojson").write_text(json.dumps(collection([point(179.995, -16.005), polygon(ring)])))
    line = refused_untouched(work, capsys, "scenario", "import", "fiji.geojson", "--out", "o.toml")
    assert line.startswith(
        "uavjrc: error: fiji.geojson: features[1].geometry.coordinates[0][0]: the edge from vertex 0 crosses "
        "the antimeridian"
    ), line


def test_targets_either_side_of_the_antimeridian_import_without_a_polygon(
    work: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    (work / "fiji.geojson").write_text(json.dumps(collection([point(179.999, -16.0), point(-179.999, -16.0)])))
    assert main(["scenario", "import", "fiji.geojson", "--out", "o.toml"]) == 0
    out = capsys.readouterr().out
    assert "2 targets" in out and "area 614 m x 400 m" in out  # 0.002 deg of longitude at 16 S is 214 m


# --- channel parameter ranges ----------------------------------------------------------------------


@pytest.mark.parametrize(
    ("table", "field", "value"),
    [
        ("a = -9.61", "a", "-9.61"),
        ("b = -0.16", "b", "-0.16"),
        ("b = 0.0", "b", "0.0"),
        ("a = 0", "a", "0.0"),
        ("a = 1e6", "a", "1000000.0"),
        ("b = 50.0", "b", "50.0"),
    ],
)
def test_an_elevation_channel_parameter_out_of_range_is_refused(
    work: Path, capsys: pytest.CaptureFixture[str], table: str, field: str, value: str
) -> None:
    (work / "c.toml").write_text(f'name = "t"\n[channel]\nname = "elevation"\n{table}\n{T2}')
    line = refused_untouched(work, capsys, "solve", "c.toml", "--out", "o.json")
    high = {"a": "100", "b": "5"}[field]
    assert line == f"uavjrc: error: c.toml: channel.{field}: must be greater than 0 and at most {high}, got {value}"


def test_a_result_with_a_negative_channel_parameter_is_refused(work: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (work / "c.json").write_text(json.dumps({**EX, "channel": {"name": "elevation", "a": -9.61, "b": 0.16}}))
    line = refused_untouched(work, capsys, "evaluate", "c.json", "--out", "o.json")
    assert line == "uavjrc: error: c.json: channel.a: must be greater than 0 and at most 100, got -9.61"


def test_the_channel_api_refuses_out_of_range_parameters() -> None:
    with pytest.raises(InputError, match=r"^channel.b: must be greater than 0"):
        ElevationAngleChannel(b=-0.16)
    with pytest.raises(InputError, match=r"^channel.a: must be greater than 0"):
        make_channel({"name": "elevation", "a": -1.0})
    with pytest.raises(InputError, match=r"^channel.a: must be a finite number"):
        ElevationAngleChannel(a=float("nan"))


def test_every_allowed_elevation_channel_gives_positive_finite_gains() -> None:
    """The ranges' corners, at every elevation from the horizon to overhead: 0 < h < inf, gradient finite."""
    params = Params()
    theta = np.radians(np.linspace(0.0, 90.0, 91))
    delta = 300.0 * np.column_stack([np.cos(theta), np.zeros_like(theta), np.sin(theta)])
    low, high = ElevationAngleChannel.RANGES["a"], ElevationAngleChannel.RANGES["b"]
    for a in (1e-9, 1.0, low[1]):
        for b in (1e-9, 0.16, high[1]):
            with np.errstate(all="raise"):
                h, grad = ElevationAngleChannel(a=a, b=b).gain_grad(delta, params)
            assert np.all(np.isfinite(h) & (h > 0)) and np.all(np.isfinite(grad)), (a, b)
            # between the NLoS-only and LoS-only gains of eq. (5) at that distance
            base = 1.0 / (params.k0 * 300.0**2)
            assert np.all(h <= base / min(params.mu_los, params.mu_nlos) * (1 + 1e-12))
            assert np.all(h >= base / max(params.mu_los, params.mu_nlos) * (1 - 1e-12))


@pytest.mark.parametrize("where", ["toml", "set"])
def test_both_los_probabilities_zero_are_refused_not_a_division_by_zero(
    work: Path, capsys: pytest.CaptureFixture[str], where: str
) -> None:
    if where == "toml":
        (work / "p.toml").write_text(f'name = "t"\n[params]\nlos_prob = 0.0\nnlos_prob = 0.0\n{T2}')
        argv = ["solve", "p.toml", "--out", "o.json"]
    else:
        argv = ["solve", "s.toml", "--set", "los_prob=0", "--set", "nlos_prob=0", "--out", "o.json"]
    line = refused_untouched(work, capsys, *argv)
    assert "los_prob and nlos_prob are both 0, so eq. (5)'s attenuation" in line
    assert line.startswith("uavjrc: error: p.toml: " if where == "toml" else "uavjrc: error: --set: ")


# --- reproduce --out: only its own folder ------------------------------------------------------------

REPRO = ["reproduce", "--seeds", "1", "--methods", "djrc", "--targets", "2", "--powers", "30", "--workers", "1"]
REPRO += ["--only", "fig4"]


@pytest.mark.parametrize("fresh", [False, True])
def test_reproduce_refuses_a_folder_holding_files_it_did_not_write(
    work: Path, capsys: pytest.CaptureFixture[str], fresh: bool
) -> None:
    (work / "mine").mkdir()
    (work / "mine" / "fig5.csv").write_text("my own table\n")
    (work / "mine" / "report.md").write_text("# my notes\n")
    line = refused_untouched(work, capsys, *REPRO, "--out", "mine", *(["--fresh"] if fresh else []))
    assert line.startswith(
        "uavjrc: error: mine: --out: holds files that uavjrc reproduce did not write (fig5.csv, report.md)"
    ), line


def test_reproduce_resumes_and_starts_fresh_in_its_own_folder_only(
    work: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main([*REPRO, "--out", "run"]) == 0
    manifest = json.loads((work / "run" / "manifest.json").read_text())
    names = {p.name for p in (work / "run").iterdir()}
    assert manifest["written_by"] == "uavjrc reproduce" and names <= set(manifest["files"])
    capsys.readouterr()
    assert main([*REPRO, "--out", "run"]) == 0
    assert "(0 computed" in capsys.readouterr().out  # resumed: the stored part is used
    assert main([*REPRO, "--out", "run", "--fresh"]) == 0
    assert (work / "run" / "fig4.csv").is_file()
    capsys.readouterr()
    (work / "run" / "notes.txt").write_text("the user's\n")
    line = refused_untouched(work, capsys, *REPRO, "--out", "run", "--fresh")
    assert "holds files that uavjrc reproduce did not write (notes.txt)" in line


@pytest.mark.slow  # a few seconds: 256 MiB read, or two reproductions
def test_reproduce_adopts_its_folder_from_before_the_manifest(work: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main([*REPRO, "--out", "run"]) == 0
    (work / "run" / "manifest.json").unlink()  # as an older uavjrc left it: config.json, parts, outputs
    capsys.readouterr()
    assert main([*REPRO, "--out", "run"]) == 0
    assert "(0 computed" in capsys.readouterr().out
    assert json.loads((work / "run" / "manifest.json").read_text())["written_by"] == "uavjrc reproduce"


def test_reproduce_refuses_a_folder_whose_config_is_not_a_run_record(
    work: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    (work / "odd").mkdir()
    (work / "odd" / "config.json").write_text(json.dumps({"theme": "dark"}))
    (work / "odd" / "report.md").write_text("# my notes\n")
    line = refused_untouched(work, capsys, *REPRO, "--out", "odd", "--fresh")
    assert "holds files that uavjrc reproduce did not write (config.json, report.md)" in line


def test_reproduce_refuses_a_folder_whose_manifest_is_not_its_own(
    work: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    (work / "odd").mkdir()
    (work / "odd" / "manifest.json").write_text(json.dumps({"files": ["fig5.csv"]}))
    (work / "odd" / "fig5.csv").write_text("my own table\n")
    line = refused_untouched(work, capsys, *REPRO, "--out", "odd", "--fresh")
    assert line.startswith("uavjrc: error: odd/manifest.json: is not the manifest of uavjrc reproduce"), line
