"""report.html of `stow track`, opened in a real headless browser (Debian's chromium, driven through its
chromedriver by selenium): every picture loads, the page is not blank, the animation steps through the
frames, and the scores are the ones `stow eval` gives for the same run."""

from __future__ import annotations

import base64
import json
import shutil

import cv2
import numpy as np
import pytest
from conftest import tiny_weights

from stow.cli import main
from stow.data import ytvis
from stow.eval.evaluate import evaluate, percent

CHROMIUM = shutil.which("chromium")
pytestmark = pytest.mark.skipif(CHROMIUM is None, reason="no chromium on this machine: the report's browser test "
                                                         "needs Debian's chromium and chromium-driver (.ci/run "
                                                         "installs them: apt-get install chromium chromium-driver)")


@pytest.fixture(scope="module")
def browser():
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    driver_path = shutil.which("chromedriver")
    assert driver_path, "chromium is here but chromedriver is not: apt-get install chromium-driver"
    options = webdriver.ChromeOptions()
    options.binary_location = CHROMIUM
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
                 "--out", str(out), "--gt", str(gt), "--score-threshold", "0", "--quiet"]) == 0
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
                 "--score-threshold", "0", "--quiet"]) == 0
    images = open_page(browser, out / "report.html")
    assert all(i["complete"] and i["width"] > 0 for i in images)
    assert sum(i["cls"] == "animation" for i in images) == 1
    body = browser.find_element("tag name", "body").text
    assert "first 1 of the 2 videos" in body
    figures = evaluate(tabletop_dir / "annotations.json", out / "results.json")
    assert percent(figures["tracking"]["HOTA"]) in browser.find_element("id", "metrics").text
