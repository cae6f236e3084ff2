"""Every shipped report, rendered in headless Chromium as a reader would open it.

Checked from the DOM after load (a small probe script appended to a copy of the page
writes what it measured into the page, read back with --dump-dom) and from a
screenshot: every image loaded and decoded, no table (or the scroll box holding a wide
raw table) reaches past the page width and the page never scrolls sideways, and the
first figure starts within the first screen. Skipped, with the reason, only where no
Chromium is installed (``.ci/run`` installs Debian's ``chromium``).
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
REPORTS = sorted((ROOT / "report").glob("*/report.html"))
WIDTH, HEIGHT = 1280, 900
BROWSER = next(
    (b for b in ("chromium", "chromium-browser", "google-chrome") if shutil.which(b)), None
)
FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--hide-scrollbars",
    f"--window-size={WIDTH},{HEIGHT}",
]
PROBE = """
<script>
window.addEventListener("load", () => {
  const width = document.documentElement.clientWidth;
  const height = window.innerHeight;
  const images = Array.from(document.images);
  const broken = images.filter(i => !i.complete || i.naturalWidth === 0).map(i => i.alt);
  const external = images.filter(i => !i.src.startsWith("data:")).map(i => i.src);
  const first = document.querySelector("figure img");
  const firstTop = first ? first.getBoundingClientRect().top + window.scrollY : null;
  // open every fold, so the raw tables are laid out and measured too
  document.querySelectorAll("details").forEach(d => { d.open = true; });
  const wide = Array.from(document.querySelectorAll("table")).filter(t => {
    const box = (t.closest(".scroll") || t).getBoundingClientRect();
    return box.right > width + 1;
  }).map(t => t.textContent.slice(0, 60));
  const captioned = Array.from(document.querySelectorAll("p.caption + .scroll > table"))
    .filter(t => t.getBoundingClientRect().right > width + 1).map(t => t.textContent.slice(0, 60));
  // Markdown that leaked into the page: a table cell showing its ** instead of bold
  const markdown = Array.from(document.querySelectorAll("td, th"))
    .filter(c => c.textContent.includes("**")).map(c => c.textContent.slice(0, 40));
  const out = document.createElement("pre");
  out.id = "vprbench-probe";
  out.textContent = "PROBE" + JSON.stringify({
    width, height, images: images.length, broken, external, firstTop, wide, captioned,
    markdown, pageWidth: document.documentElement.scrollWidth,
  }) + "PROBE";
  document.body.appendChild(out);
});
</script>
"""

pytestmark = pytest.mark.skipif(
    BROWSER is None,
    reason="no Chromium on this machine (apt-get install -y chromium; .ci/run installs it)",
)


def _chromium(tmp_path: Path, *args: str) -> subprocess.CompletedProcess:
    profile = tmp_path / f"profile-{len(list(tmp_path.iterdir()))}"
    profile.mkdir()
    return subprocess.run(
        [BROWSER, *FLAGS, f"--user-data-dir={profile}", *args],
        capture_output=True,
        text=True,
        timeout=120,
    )


def test_there_are_shipped_reports():
    names = {p.parent.name for p in REPORTS}
    assert {"quickstart", "exp1_losses", "exp2_robustness", "exp3_environments"} <= names


@pytest.mark.slow
@pytest.mark.parametrize("report", REPORTS, ids=lambda p: p.parent.name)
def test_report_renders(report: Path, tmp_path: Path):
    page = tmp_path / "page.html"
    # the probe runs in a copy beside nothing else: a figure that is not embedded fails
    page.write_text(report.read_text().replace("</body>", PROBE + "</body>"))
    dom = _chromium(tmp_path, "--virtual-time-budget=10000", "--dump-dom", page.as_uri())
    found = re.search(r"PROBE(\{.*?\})PROBE", dom.stdout)
    assert found, f"no probe output from {BROWSER}: {dom.stderr[-500:]}"
    probe = json.loads(found.group(1))
    assert probe["width"] > 1000  # the window size took effect
    assert probe["images"] > 0, "a report without a figure"
    assert probe["broken"] == [] and probe["external"] == []
    assert probe["wide"] == [] and probe["captioned"] == []
    assert probe["markdown"] == [], "Markdown shown as text in a table cell"
    assert probe["pageWidth"] <= probe["width"]
    assert probe["firstTop"] is not None and probe["firstTop"] < probe["height"]

    shot = tmp_path / "shot.png"
    _chromium(tmp_path, f"--screenshot={shot}", report.as_uri())
    import matplotlib.image as mpimg

    pixels = mpimg.imread(shot)  # (H, W, C) floats in [0, 1]
    assert pixels.shape[:2] == (HEIGHT, WIDTH)
    ink = (pixels[..., :3].mean(axis=2) < 0.9).mean()  # share of non-white pixels
    assert ink > 0.02, "the first screen is (almost) blank"
    colours = np.unique((pixels[..., :3] * 255).astype(np.uint8).reshape(-1, 3), axis=0)
    assert len(colours) > 16, "the first screen shows no figure (too few colours)"


@pytest.mark.slow
def test_board_page_renders(tmp_path: Path):
    import pandas as pd

    from vprbench.board import Board, write_board

    table = pd.DataFrame(
        {"R@1 cloudy": [80.0, 85.5], "R@1 avg": [80.0, 85.5],
         "R@1 vs baseline": ["baseline", "+5.50 (better, p=0.001)"]},
        index=pd.Index(["raw | loss=none", "mine | loss=CV_TL->BH"], name="model"),
    )  # fmt: skip
    board = Board(table, "raw | loss=none", ["a", "b"], ["localization.d (a: 0.5, b: 1.0)"])
    write_board(board, tmp_path)
    page = tmp_path / "page.html"
    page.write_text((tmp_path / "board.html").read_text().replace("</body>", PROBE + "</body>"))
    dom = _chromium(tmp_path, "--virtual-time-budget=10000", "--dump-dom", page.as_uri())
    found = re.search(r"PROBE(\{.*?\})PROBE", dom.stdout)
    assert found, f"no probe output from {BROWSER}: {dom.stderr[-500:]}"
    probe = json.loads(found.group(1))
    assert probe["markdown"] == [] and probe["wide"] == []
    assert "CV_TL-&gt;BH" in dom.stdout or "CV_TL->BH" in dom.stdout
