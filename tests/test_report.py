"""report.html of `stow track`, opened in a real headless browser (Debian's chromium, driven through its
chromedriver by selenium): every picture loads, the page is not blank, the animation steps through the
frames, and the scores are the ones `stow eval` gives for the same run. Without chromium the browser
tests skip, unless STOW_REQUIRE_BROWSER=1 (as .ci/run sets), where they fail: CI cannot skip them silently."""

from __future__ import annotations

import ast
import base64
import json
import os
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
from conftest import tiny_weights

import stow
from stow.cli import main
from stow.data import ytvis
from stow.eval.evaluate import evaluate, percent


@pytest.fixture(scope="module")
def browser():
    missing = [name for name in ("chromium", "chromedriver") if shutil.which(name) is None]
    if missing:
        reason = (f"no {' or '.join(missing)} on this machine: the report's browser tests need Debian's chromium and "
                  "chromium-driver (.ci/run installs them: apt-get install chromium chromium-driver)")
        if os.environ.get("STOW_REQUIRE_BROWSER") == "1":
            pytest.fail(f"{reason}; STOW_REQUIRE_BROWSER=1 makes that a failure")
        pytest.skip(reason)
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    driver_path = shutil.which("chromedriver")
    options = webdriver.ChromeOptions()
    options.binary_location = shutil.which("chromium")
    for argument in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                     "--window-size=1280,1600"):
        options.add_argument(argument)
    driver = webdriver.Chrome(service=Service(driver_path), options=options)  # a path given: nothing is downloaded
    yield driver
    driver.quit()


def open_page(browser, path) -> list[dict]:
    """Load a page from disk; every <img> with whether it loaded and its decoded size."""
    browser.get(path.absolute().as_uri())
    assert browser.execute_script("return document.readyState") == "complete"
    return browser.execute_script(
        "return Array.from(document.images).map(i => ({alt: i.alt, complete: i.complete, width: i.naturalWidth, "
        "height: i.naturalHeight, cls: i.className, src: i.src}))")


def test_report_shows_every_frame_track_and_score(browser, tabletop_dir, tmp_path):
    data = ytvis.load(tabletop_dir / "annotations.json")
    video = data["videos"][0]
    frames = tmp_path / "frames"
    frames.mkdir()
    for t, name in enumerate(video["file_names"]):
        shutil.copy(tabletop_dir / name, frames / f"{t:02d}.png")
    gt = tmp_path / "gt.json"
    gt.write_text(json.dumps({**data, "videos": [video],
                              "annotations": [a for a in data["annotations"] if a["video_id"] == video["id"]]}))
    out = tmp_path / "tracked"
    assert main(["track", "--weights", str(tiny_weights(tmp_path / "w.safetensors")), "--input", str(frames),
                 "--out", str(out), "--gt", str(gt), "--delta-score", "0", "--quiet"]) == 0
    results = json.loads((out / "results.json").read_text())
    seen = sum(m is not None for r in results for m in r["segmentations"])

    images = open_page(browser, out / "report.html")
    assert all(i["complete"] and i["width"] > 0 and i["height"] > 0 for i in images), \
        [i["alt"] for i in images if not i["width"]]
    assert len(images) == 1 + video["length"] + seen  # the animation, every frame, every cell where a track was seen
    assert all(i["src"].startswith("data:image/") for i in images)  # inline: nothing to fetch
    shot = cv2.imdecode(np.frombuffer(browser.get_screenshot_as_png(), np.uint8), cv2.IMREAD_COLOR)
    assert shot.std() > 20 and len(np.unique(shot.reshape(-1, 3), axis=0)) > 1000  # drawn, not blank

    animation = next(i for i in images if i["cls"] == "animation")
    ok, decoded = cv2.imdecodeanimation(np.frombuffer(base64.b64decode(animation["src"].split(",", 1)[1]), np.uint8))
    assert ok and len(decoded.frames) == video["length"]
    assert not all(np.array_equal(decoded.frames[0], f) for f in decoded.frames[1:])

    figures = evaluate(gt, out / "results.json")
    table = browser.find_element("id", "metrics").text
    for group in ("video", "image", "tracking"):
        for name in ("AP", "HOTA", "IDF1"):
            if name in figures[group]:
                assert name in table and percent(figures[group][name]) in table
    tracks_table = browser.find_element("css selector", "table.tracks").text
    assert all(f"{r['score']:.2f}" in tracks_table for r in results)


def test_a_dataset_report_pictures_the_first_videos_and_scores_them_all(browser, tabletop_dir, tmp_path):
    out = tmp_path / "tracked"
    assert main(["track", "--weights", str(tiny_weights(tmp_path / "w.safetensors")), "--data", str(tabletop_dir),
                 "--out", str(out), "--gt", str(tabletop_dir / "annotations.json"), "--report-videos", "1",
                 "--delta-score", "0", "--quiet"]) == 0
    images = open_page(browser, out / "report.html")
    assert all(i["complete"] and i["width"] > 0 for i in images)
    assert sum(i["cls"] == "animation" for i in images) == 1
    body = browser.find_element("tag name", "body").text
    assert "first 1 of the 2 videos" in body
    figures = evaluate(tabletop_dir / "annotations.json", out / "results.json")
    assert percent(figures["tracking"]["HOTA"]) in browser.find_element("id", "metrics").text


def test_a_long_sequence_pictures_its_first_report_frames(browser, tabletop_dir, tmp_path):
    """--report-frames caps the frames pictured (the page would grow with every frame), says so in the
    page, and the tracks' seen counts still cover the whole sequence."""
    video = ytvis.load(tabletop_dir / "annotations.json")["videos"][0]
    frames = tmp_path / "frames"
    frames.mkdir()
    for t, name in enumerate(video["file_names"]):
        shutil.copy(tabletop_dir / name, frames / f"{t:02d}.png")
    out = tmp_path / "tracked"
    assert main(["track", "--weights", str(tiny_weights(tmp_path / "w.safetensors")), "--input", str(frames),
                 "--out", str(out), "--report-frames", "2", "--delta-score", "0", "--quiet"]) == 0
    results = json.loads((out / "results.json").read_text())
    images = open_page(browser, out / "report.html")
    assert all(i["complete"] and i["width"] > 0 for i in images)
    seen_early = sum(m is not None for r in results for m in r["segmentations"][:2])
    assert len(images) == 1 + 2 + seen_early  # the animation, two frames, their cells
    animation = next(i for i in images if i["cls"] == "animation")
    ok, decoded = cv2.imdecodeanimation(np.frombuffer(base64.b64decode(animation["src"].split(",", 1)[1]), np.uint8))
    assert ok and len(decoded.frames) == 2
    assert f"first 2 of the {video['length']} frames" in browser.find_element("tag name", "body").text
    tracks_table = browser.find_element("css selector", "table.tracks").text
    assert all(f"{sum(m is not None for m in r['segmentations'])} of {video['length']}" in tracks_table
               for r in results)


def _stow_imports(package: str) -> set[str]:
    """The stow modules that the modules of a stow package import."""
    folder = Path(stow.__file__).parent / package
    imported = set()
    for path in folder.glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module:
                imported.add(node.module)
            elif isinstance(node, ast.Import):
                imported.update(alias.name for alias in node.names)
    return {name for name in imported if name.startswith("stow.")}


def test_the_report_sits_above_tracking_and_scoring():
    """DESIGN's data flow: eval consumes tracks, and the report reads both; nothing imports upward."""
    tracking, scoring = _stow_imports("track"), _stow_imports("eval")
    assert not {name for name in tracking if name.startswith(("stow.eval", "stow.track_report"))}
    assert not {name for name in scoring if name.startswith("stow.track")}  # stow.track and stow.track_report
