"""operation.html in a real headless Chromium, offline: the test drags the time slider."""

from __future__ import annotations

import json
import re
import subprocess
from pathlib import Path

import numpy as np
import pytest

from test_view import CHROMIUM_FLAGS, _chromium
from uavjrc import Scenario
from uavjrc.formats.operation_report import SERVED_COLOUR, WAITING_COLOUR, operation_html
from uavjrc.operations import Event, operate

# Press the slider's rail at its right end like a mouse would, once the plot is drawn, then report
# the victims' colours once that step is drawn.
DRIVE = """
<script>
window.addEventListener("load", () => {
  const gd = document.querySelector(".js-plotly-plot");
  const drive = () => {
    const rail = gd && gd.querySelector(".slider-rail-touch-rect");
    if (!rail || !gd._fullLayout || !gd.data[3]) { setTimeout(drive, 200); return; }  // not drawn yet
    const before = JSON.stringify(gd.data[3].marker.color);
    const report = () => document.body.setAttribute("data-report", JSON.stringify({
      before: JSON.parse(before), after: gd.data[3].marker.color, names: gd.data[3].text,
      active: gd._fullLayout.sliders[0].active}));
    let tries = 0;  // until the step under the mouse is drawn (the trace's names change), at most 10 s;
    // a press that plotly took before its slider was ready is pressed again every second
    const poll = () => {
      if (gd.data[3].text.length !== JSON.parse(before).length || ++tries > 100) { report(); return; }
      if (tries % 10 === 0) press();
      setTimeout(poll, 100);
    };
    const press = () => {  // the rail anew each time: plotly may have drawn the slider again
      const rail = gd.querySelector(".slider-rail-touch-rect");
      const box = rail.getBoundingClientRect();
      const at = {clientX: box.right - 2, clientY: box.top + box.height / 2, bubbles: true, cancelable: true,
                  view: window, button: 0, buttons: 1};
      rail.dispatchEvent(new MouseEvent("mousedown", at));
      gd.dispatchEvent(new MouseEvent("mouseup", at));
    };
    press();
    setTimeout(poll, 100);
  };
  setTimeout(drive, 500);
});
</script>
"""


@pytest.fixture(scope="module")
def page(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, object]:
    sc = Scenario(Scenario.random(3, 4).targets, target_names=("a", "b", "c"))
    op = operate(sc, [Event(600.0, "victim", "d", (800.0, 800.0))], 1200.0, sample_s=20.0)
    html = operation_html(op).replace("</body>", DRIVE + "</body>")
    path = tmp_path_factory.mktemp("opview") / "operation.html"
    path.write_text(html)
    return path, op


def test_page_is_offline(page) -> None:
    path, _ = page
    assert not re.search(r"<script[^>]+src=\"?https?:", path.read_text())


@pytest.mark.slow  # about 7 s of headless Chromium
def test_chromium_slider_moves_to_the_last_sample(page, tmp_path: Path) -> None:
    path, op = page
    flags = [f for f in CHROMIUM_FLAGS if not f.startswith("--virtual-time-budget")]
    cmd = [_chromium(), *flags, "--virtual-time-budget=30000", f"--user-data-dir={tmp_path / 'profile'}"]
    cmd += ["--dump-dom", path.as_uri()]
    dom = subprocess.run(cmd, capture_output=True, timeout=90, check=True, text=True).stdout
    found = re.search(r'data-report="([^"]*)"', dom)
    assert found, "the page script did not run"
    report = json.loads(found.group(1).replace("&quot;", '"'))
    first, last = op.samples[0], op.samples[-1]
    # At t = 0 nobody is served yet; at the last sample the four victims, as the samples say.
    assert report["before"] == [WAITING_COLOUR] * len(first["known"])
    expect = [SERVED_COLOUR if n in last["served"] else WAITING_COLOUR for n in last["known"]]
    assert report["names"] == last["known"] and report["after"] == expect
    assert report["active"] == int(np.unique(np.linspace(0, len(op.samples) - 1, len(op.samples))).size) - 1
