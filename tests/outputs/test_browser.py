"""The report as a reader meets it: opened in a real browser (headless Chromium; .ci/run installs
Debian's chromium where it is missing), every image loaded (natural width > 0, counted by the
page's own load handler), no console message, and a screenshot written next to the page. A copy
with a missing image and a planted console error shows the check is not blind."""

import shutil
import subprocess
import sys

import pytest

from gkin import testing

pytestmark = [pytest.mark.slow, pytest.mark.browser]

BROWSER = shutil.which("chromium") or shutil.which("chromium-browser") or shutil.which("google-chrome")


def _open(page, *extra):
    return subprocess.run(
        [
            BROWSER,
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--enable-logging=stderr",
            "--v=0",
            *extra,
            page.as_uri(),
        ],
        capture_output=True,
        text=True,
        timeout=180,
    )


@pytest.mark.skipif(BROWSER is None, reason="no Chromium on this machine (.ci/run installs Debian's chromium)")
def test_the_report_loads_in_a_browser(tmp_path):
    import re

    path = tmp_path / "s.zarr"
    for s in range(2):
        testing.synthetic_store(path, n_grains=60, n_frames=3, seed=s)
    out = tmp_path / "report"
    r = subprocess.run(
        [sys.executable, "-m", "gkin.cli", "report", str(path), "--out", str(out), "--quiet", "--movie"],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr
    page = out / "index.html"
    n_img = page.read_text().count("<img ")
    got = _open(page, "--dump-dom")
    loaded = re.search(r'data-images-loaded="(\d+)/(\d+)"', got.stdout)
    assert loaded and loaded.groups() == (str(n_img), str(n_img)), got.stdout[-500:]
    console = [ln for ln in got.stderr.splitlines() if ":CONSOLE" in ln]
    assert not console, console
    shot = out / "screenshot.png"
    _open(page, "--window-size=1200,3000", f"--screenshot={shot}")
    assert shot.is_file() and shot.stat().st_size > 10_000
    # the check sees a broken page
    bad = out / "broken.html"
    bad.write_text(
        page.read_text().replace("</body>", "<script>console.error('planted')</script><img src='missing.png'></body>")
    )
    got = _open(bad, "--dump-dom")
    loaded = re.search(r'data-images-loaded="(\d+)/(\d+)"', got.stdout)
    assert loaded.groups() == (str(n_img), str(n_img + 1))
    assert any("planted" in ln for ln in got.stderr.splitlines() if ":CONSOLE" in ln)
