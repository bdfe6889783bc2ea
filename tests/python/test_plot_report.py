"""plot and report on mdreg-eval's results: files exist, images are non-trivial, every measure is named."""

import re
import shutil
import subprocess
import sys

import numpy as np
import pytest

import mdreg
from mdreg.results import MEASURES_2D, MEASURES_3D, MEASURES_FUSED

CHARTS = {"error_2d": MEASURES_2D + MEASURES_FUSED, "error_3d": MEASURES_3D + MEASURES_FUSED, "timing": mdreg.MEASURES}


def non_trivial_png(path, min_w=500, min_h=250):
    import matplotlib.image

    img = matplotlib.image.imread(str(path))
    h, w = img.shape[:2]
    assert w >= min_w and h >= min_h, f"{path}: {w}x{h}"
    rgb = img[..., :3]
    ink = (rgb < 0.9).any(axis=2).mean()  # share of pixels that are not (near) white
    colours = len(np.unique((rgb * 255).astype(np.uint8).reshape(-1, 3), axis=0))
    assert 0.02 < ink < 0.9 and colours > 20, f"{path}: ink {ink:.3f}, {colours} colours"


@pytest.fixture(scope="module")
def plots(tmp_path_factory, eval_results):
    out = tmp_path_factory.mktemp("plots")
    r = subprocess.run(
        [sys.executable, "-m", "mdreg", "plot", str(eval_results), "--out", str(out)], capture_output=True, text=True
    )
    assert r.returncode == 0, r.stderr
    return out


def test_plots(plots, eval_results):
    gts = set(mdreg.Results(eval_results).rows["gt"])
    assert gts == {"exact", "estimated"}
    for gt in gts:
        for chart in ("error_2d", "error_3d", "inlier_rate"):
            for ext in ("png", "svg"):
                assert (plots / f"{chart}_{gt}.{ext}").stat().st_size > 5000
            non_trivial_png(plots / f"{chart}_{gt}.png")
    non_trivial_png(plots / "timing.png", min_h=200)
    for chart, measures in CHARTS.items():
        name = "timing.svg" if chart == "timing" else f"{chart}_exact.svg"
        svg = (plots / name).read_text()
        for m in measures:
            assert re.search(rf">{re.escape(m)}<", svg), f"{m} not named in {name}"
        assert "(deg" in svg or "(ms" in svg  # units on the axes


@pytest.fixture(scope="module")
def report(tmp_path_factory, eval_results):
    out = tmp_path_factory.mktemp("report")
    r = subprocess.run(
        [sys.executable, "-m", "mdreg", "report", str(eval_results), "--out", str(out)], capture_output=True, text=True
    )
    assert r.returncode == 0, r.stderr
    return out


def test_report(report, eval_results):
    html = (report / "report.html").read_text()
    md = (report / "report.md").read_text()
    res = mdreg.Results(eval_results)
    for m in mdreg.MEASURES:
        assert f"<td>{m}</td>" in html and f"| {m} |" in md, m
    for sid in res.sample_ids:
        assert sid in html and sid in md
    assert html.count("data:image/png;base64,") >= 7
    assert not re.search(r"""(src|href)=['"](?!data:)""", html), "the HTML must be self-contained"
    assert "ObjFuncEstErr" in html and "numVotes" in md and "Configuration" in html
    assert res.catalogue_id in html
    assert "MDv vote clusters" in html


def test_report_renders_in_chromium(tmp_path, report):
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if not chromium:
        pytest.skip("chromium is not installed (apt-get install -y chromium)")
    shot = tmp_path / "shot.png"
    r = subprocess.run(
        [
            chromium,
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--no-first-run",
            f"--user-data-dir={tmp_path / 'profile'}",
            "--window-size=1280,2400",
            f"--screenshot={shot}",
            f"file://{report / 'report.html'}",
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert shot.exists(), r.stderr
    non_trivial_png(shot, min_w=1280, min_h=2400)
