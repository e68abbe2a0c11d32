"""Names are escaped for every export format, and plan folders are written as a set.

Every test here drives the command line on a result JSON, as a user would, so it runs
unchanged against an older checkout (each failed there; see docs/formats.md).
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import pytest
from lxml import etree

from uavjrc.cli import main

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "victims.geojson"
#: Every C0 control character XML 1.0 forbids (all but tab, newline, carriage return).
FORBIDDEN_IN_XML = "".join(chr(c) for c in range(0x20) if chr(c) not in "\t\n\r")
MARKUP = "<a href='https://attacker.example/'>click</a><img src=x onerror=alert(1)>"


def run(capsys: pytest.CaptureFixture[str], *args: Any) -> tuple[int, str, str]:
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(scope="module")
def result_data(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    folder = tmp_path_factory.mktemp("hostile")
    assert main(["scenario", "import", str(EXAMPLE), "--out", str(folder / "s.toml")]) == 0
    assert main(["solve", str(folder / "s.toml"), "--out", str(folder / "r.json")]) == 0
    return json.loads((folder / "r.json").read_text())


def with_names(data: dict[str, Any], first: str, path: Path) -> Path:
    """The result with its first target renamed, written as JSON text (``\\ud800`` stays an escape)."""
    renamed = dict(data, target_names=[first, *data["target_names"][1:]])
    path.write_text(json.dumps(renamed), encoding="ascii")  # ensure_ascii: a lone surrogate is written as \ud800
    return path


def test_control_characters_in_names_leave_the_kml_well_formed(result_data, tmp_path: Path, capsys) -> None:
    name = f"yard{FORBIDDEN_IN_XML}end"
    source = with_names(result_data, name, tmp_path / "r.json")
    assert run(capsys, "export", source, "--format", "kml", "--out", tmp_path / "r.kml")[0] == 0
    root = etree.parse(str(tmp_path / "r.kml"))  # raises on a file that is not well-formed XML
    names = root.xpath("//k:Placemark/k:name/text()", namespaces={"k": "http://www.opengis.net/kml/2.2"})
    assert "yard" + "\ufffd" * len(FORBIDDEN_IN_XML) + "end" in names


def _plotly_texts(html: str) -> list[str]:
    """Every string of the figure data and layout handed to ``Plotly.newPlot`` in the page."""
    start = html.index("Plotly.newPlot(")
    decoder = json.JSONDecoder()
    pos = html.index(",", start) + 1
    found: list[str] = []
    for _ in range(2):  # data, then layout
        while html[pos] in " \n\r\t":
            pos += 1
        value, pos = decoder.raw_decode(html, pos)
        pos = html.index(",", pos) + 1
        stack = [value]
        while stack:
            item = stack.pop()
            if isinstance(item, str):
                found.append(item)
            elif isinstance(item, dict):
                stack.extend(item.values())
            elif isinstance(item, list):
                stack.extend(item)
    return found


def test_markup_in_names_stays_text_in_the_view(result_data, tmp_path: Path, capsys) -> None:
    source = with_names(result_data, MARKUP, tmp_path / "r.json")
    assert run(capsys, "view", source, "--out", tmp_path / "r.html")[0] == 0
    texts = _plotly_texts((tmp_path / "r.html").read_text(encoding="utf-8"))
    shown = [t for t in texts if "attacker.example" in t]
    assert shown, "the name is not in the page at all"
    # plotly renders <a href>, <b>, <br> in hover text and titles as markup: the name must arrive as entities
    for text in shown:
        assert not re.search(r"<\s*(a|img)\b", text, re.IGNORECASE), text
        assert "&lt;a href=&#x27;https://attacker.example/&#x27;&gt;click&lt;/a&gt;" in text


def test_a_lone_surrogate_in_a_name_gives_valid_utf8_files(result_data, tmp_path: Path, capsys) -> None:
    source = with_names(result_data, "x\ud800y", tmp_path / "r.json")
    for fmt, suffix in (("geojson", "geojson"), ("kml", "kml")):
        out = tmp_path / f"r.{suffix}"
        code, _, err = run(capsys, "export", source, "--format", fmt, "--out", out)
        assert code == 0, err
        text = out.read_bytes().decode("utf-8")  # strict UTF-8
        assert "x\ufffdy" in text and "\\ud800" not in text.lower()
        if fmt == "geojson":
            names = [f["properties"].get("name") for f in json.loads(text)["features"]]
            assert "x\ufffdy" in names
            assert all(n is None or n.encode("utf-8") for n in names)


def test_a_lone_surrogate_in_an_imported_geojson_name(tmp_path: Path, capsys) -> None:
    text = EXAMPLE.read_text(encoding="utf-8").replace('"school yard"', '"school\\ud800yard"', 1)
    assert "\\ud800" in text
    (tmp_path / "v.geojson").write_text(text, encoding="utf-8")
    code, _, err = run(capsys, "scenario", "import", tmp_path / "v.geojson", "--out", tmp_path / "s.toml")
    assert code == 0 and err == ""
    assert "school\ufffdyard" in (tmp_path / "s.toml").read_bytes().decode("utf-8")


# --- plan folders as a set ---------------------------------------------------------------


def fewer_targets(data: dict[str, Any], keep: int, path: Path) -> Path:
    """The result cut to its first ``keep`` UAVs (and targets), written to ``path``."""
    cut = json.loads(json.dumps(data))
    for key in ("targets", "weights", "rcs_m2", "uavs", "gamma", "radar_snr", "radar_range_m", "sinr", "rate_bps"):
        if isinstance(cut.get(key), list):
            cut[key] = cut[key][:keep]
    cut["target_names"] = cut["target_names"][:keep]
    cut["violations"] = []
    cut["history"] = {"mode": "totals", "eta_total": [], "rate_total_bps": [], "n_satisfied": []}
    path.write_text(json.dumps(cut))
    return path


@pytest.mark.parametrize("fmt", ["qgc", "wpl"])
def test_a_reused_plan_folder_keeps_no_stale_plans(result_data, fmt: str, tmp_path: Path, capsys) -> None:
    big = tmp_path / "big.json"
    big.write_text(json.dumps(result_data))
    out = tmp_path / "plans"
    assert run(capsys, "export", big, "--format", fmt, "--out", out)[0] == 0
    before = sorted(p.name for p in out.iterdir())
    assert len(before) == len(result_data["uavs"]) + 1
    small = fewer_targets(result_data, 2, tmp_path / "small.json")
    code, stdout, err = run(capsys, "export", small, "--format", fmt, "--out", out)
    assert code == 0, err
    suffix = ".plan" if fmt == "qgc" else ".waypoints"
    after = sorted(p.name for p in out.iterdir())
    assert after == sorted(f"{n}{suffix}" for n in ("uav-0", "uav-1", "fbs"))
    stale = sorted(set(before) - set(after))
    assert stale and all(name in stdout for name in stale) and "stale" in stdout


def test_a_failed_export_leaves_the_folder_as_it_was(result_data, tmp_path: Path, capsys) -> None:
    source = tmp_path / "r.json"
    source.write_text(json.dumps(result_data))
    out = tmp_path / "plans"
    out.mkdir()
    (out / "uav-1.plan").mkdir()  # a folder where a plan must go: the set cannot be written
    (out / "uav-1.plan" / "keep").write_text("x")
    code, _, err = run(capsys, "export", source, "--format", "qgc", "--out", out)
    assert code == 2 and err.count("\n") == 1 and err.startswith("uavjrc: error: ")
    assert sorted(p.relative_to(out).as_posix() for p in out.rglob("*")) == ["uav-1.plan", "uav-1.plan/keep"]


def test_a_folder_holding_other_files_is_refused_untouched(result_data, tmp_path: Path, capsys) -> None:
    source = tmp_path / "r.json"
    source.write_text(json.dumps(result_data))
    out = tmp_path / "plans"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    code, _, err = run(capsys, "export", source, "--format", "wpl", "--out", out)
    assert code == 2 and "notes.txt" in err and err.count("\n") == 1
    assert [p.name for p in out.iterdir()] == ["notes.txt"]
