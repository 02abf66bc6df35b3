"""Tests of rovertrack.evaluation.report: a self-contained page that renders in Chromium."""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest

from rovertrack.errors import DatasetError
from rovertrack.evaluation.report import run_folders, write_report

_CHECK = """<script>
window.addEventListener('load', function () {
  var imgs = document.images, ok = 0, bad = 0;
  for (var i = 0; i < imgs.length; i++) {
    if (imgs[i].complete && imgs[i].naturalWidth > 0) ok++; else bad++;
  }
  var full = document.querySelectorAll('[data-full]'), left = full.length, fok = 0;
  function done() {
    var d = document.createElement('div'); d.id = 'imgcheck';
    d.textContent = 'ok=' + ok + ' bad=' + bad + ' full=' + fok + '/' + full.length;
    document.body.appendChild(d);
  }
  if (!left) done();
  full.forEach(function (el) {
    var im = new Image();
    im.onload = function () { if (im.naturalWidth > 0) fok++; if (--left === 0) done(); };
    im.onerror = function () { if (--left === 0) done(); };
    im.src = el.getAttribute('data-full');
  });
});
</script></body>"""


def _chromium() -> str | None:
    for name in ("chromium", "chromium-browser", "google-chrome"):
        found = shutil.which(name)
        if found:
            return found
    return "/usr/bin/chromium" if Path("/usr/bin/chromium").exists() else None


def test_report_is_self_contained(small_run: Path) -> None:
    path = write_report(small_run)
    assert path == small_run / "report.html"
    text = path.read_text()
    srcs = re.findall(r'<img[^>]* src="([^"]*)"', text)
    assert len(srcs) >= 3 + 8  # plots + one thumbnail per image
    assert all(s.startswith("data:image/") for s in srcs)  # nothing outside the file
    assert not re.search(r'(?:src|href)="(?!data:|#)', text)
    for needle in ("ncc_min_score", "median_err_px", "handoff_err_px", "provenance"):
        assert needle in text
    assert len(re.findall(r"data-full=\"data:image/jpeg;base64,", text)) == 8


def test_report_shows_the_figures_in_mm_before_the_pixels(small_run: Path) -> None:
    """The simulated traverse has range maps: the surface offsets (mm) and the rover-frame
    target are in the table, each physical figure ahead of its pixel one, and plotted."""
    text = write_report(small_run).read_text()
    keys = ("final_surface_offset_mm", "final_err_px", "target_err_rover_mm", "target_err_m")
    at = [text.index(f'<td class="l">{k}</td>') for k in keys]
    assert at == sorted(at)
    assert 'alt="surface offset per frame of small"' in text
    assert "target in the rover frame" in text


def test_report_renders_in_headless_chromium(small_run: Path, tmp_path: Path) -> None:
    exe = _chromium()
    if exe is None:
        pytest.skip("no Chromium here (make test installs Debian's chromium when run as root)")
    page = tmp_path / "page.html"
    text = write_report(small_run, tmp_path / "r.html").read_text()
    page.write_text(text.replace("</body>", _CHECK, 1))
    n_img = len(re.findall(r"<img\b", text))
    cmd = [exe, "--headless", "--disable-gpu", "--no-sandbox", "--disable-dev-shm-usage",
           f"--user-data-dir={tmp_path / 'profile'}", "--virtual-time-budget=20000",
           "--dump-dom", page.as_uri()]  # fmt: skip
    try:
        out = subprocess.run(cmd, capture_output=True, text=True, timeout=90, check=False)
    except (OSError, subprocess.TimeoutExpired) as err:
        pytest.skip(f"Chromium could not be run here: {err}")
    if "<html" not in out.stdout:  # Chromium is there but cannot start (sandbox, display...)
        pytest.skip(f"Chromium did not render (rc {out.returncode}): {out.stderr[-500:]}")
    m = re.search(r'id="imgcheck">ok=(\d+) bad=(\d+) full=(\d+)/(\d+)<', out.stdout)
    assert m, out.stderr[-2000:]
    ok, bad, full_ok, full = (int(g) for g in m.groups())
    assert (ok, bad) == (n_img, 0)
    assert full == 8 and full_ok == 8  # every overlay the viewer opens decodes


def test_report_of_one_traverse_folder_and_bad_folders(small_run: Path, tmp_path: Path) -> None:
    assert run_folders(small_run / "small") == [("small", small_run / "small")]
    assert write_report(small_run / "small", tmp_path / "one.html").stat().st_size > 10_000
    with pytest.raises(DatasetError, match=r"expected a rovertrack run output"):
        write_report(tmp_path)
    (tmp_path / "summary.json").write_text("{}")
    with pytest.raises(DatasetError, match=r"summary.json: expected the summary"):
        run_folders(tmp_path)


def test_a_failed_traverse_is_shown(small_run: Path, tmp_path: Path) -> None:
    run = tmp_path / "run"
    shutil.copytree(small_run, run)
    (run / "small" / "error.txt").write_text("DatasetError: images unreadable\n")
    text = write_report(run).read_text()
    assert "this traverse failed" in text and "images unreadable" in text
