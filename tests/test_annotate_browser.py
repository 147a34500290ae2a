"""msx annotate, end to end in headless Chromium: click labels on two keyframes, check the file, restart, resume.

Needs the Python package ``playwright`` and a Chromium binary (Debian: ``apt-get install chromium``;
``MSX_CHROMIUM`` overrides the path). ``MSX_UPDATE_SCREENSHOT=1`` also writes docs/annotator.png.
"""

from __future__ import annotations

import math
import os
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from magsuture.annotate import interpolate_keyframes, start_annotator
from magsuture.formats.labels import ORIGIN, read_labels
from magsuture.geometry import DishCalibration
from magsuture.video import VideoWriter

pytestmark = pytest.mark.browser

CHROMIUM = os.environ.get("MSX_CHROMIUM") or shutil.which("chromium") or shutil.which("chromium-browser") or "/usr/bin/chromium"
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
        "--disable-sync", "--no-first-run"]
W, H = 320, 256
DISH = DishCalibration(center_px=(160.0, 128.0), radius_px=120.0, image_size=(W, H))
LENGTH_PX = DISH.length_mm_to_px(23.5)
TOL_PX = 0.6  # a click lands on a screen pixel; the view shows ~3.5 screen px per image px


def planted(t: float) -> tuple[np.ndarray, np.ndarray]:
    """Tail and tip (px): centre and heading move linearly, so frame 5 is the interpolation of 0 and 10."""
    c = np.array([135.0 + 5.0 * t, 140.0 - 3.0 * t])
    theta = 0.3 + 0.06 * t
    d = np.array([math.cos(-theta), math.sin(-theta)]) * LENGTH_PX / 2
    return c - d, c + d


def make_video(path: Path, n: int = 12) -> Path:
    rng = np.random.default_rng(3)
    base = np.full((H, W, 3), (96, 104, 112), np.uint8)
    cv2.circle(base, (160, 128), 120, (222, 226, 228), -1, cv2.LINE_AA)
    cv2.circle(base, (160, 128), 120, (150, 156, 160), 2, cv2.LINE_AA)
    blob = np.array([[196, 52], [252, 70], [262, 124], [224, 138], [190, 100]], np.int32)
    cv2.fillPoly(base, [blob], (120, 132, 205), cv2.LINE_AA)
    base = np.clip(base + rng.normal(0, 2.5, base.shape), 0, 255).astype(np.uint8)
    with VideoWriter(path, 10.0, (W, H)) as vw:
        for t in range(n):
            img = base.copy()
            tail, tip = planted(t)
            thread = np.array([tail - [k * 4.0, -k * 2.0 + 0.5 * k * k] for k in range(12)], np.int32)
            cv2.polylines(img, [thread], False, (70, 70, 160), 1, cv2.LINE_AA)
            cv2.line(img, tuple(map(int, tail.round())), tuple(map(int, tip.round())), (55, 55, 60), 3, cv2.LINE_AA)
            cv2.putText(img, f"{t}", (8, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (240, 240, 240), 2, cv2.LINE_AA)
            vw.write(img)
    return path


@pytest.fixture(scope="module")
def browser():
    sync_api = pytest.importorskip("playwright.sync_api", reason="needs the Python package playwright (pip install playwright)")
    if not Path(CHROMIUM).exists():
        pytest.skip(f"needs Chromium at {CHROMIUM} (apt-get install chromium, or set MSX_CHROMIUM)")
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        yield b
        b.close()


def open_page(browser, url: str):
    page = browser.new_page(viewport={"width": 1400, "height": 860})
    errors: list[str] = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.goto(url)
    page.wait_for_selector("body[data-ready='1']", timeout=15_000)
    return page, errors


def wait_idle(page) -> None:
    page.wait_for_function("document.body.dataset.idle === '1'", timeout=10_000)


def wait_frame_image(page, i: int) -> None:
    page.wait_for_function(f"(() => {{ const r = window.msx.S.images.get({i}); return !!(r && r.ok); }})()", timeout=10_000)


def click_image(page, uv) -> None:
    box = page.locator("#view").bounding_box()
    x, y = page.evaluate("([u, v]) => window.msx.toScreen(u, v)", [float(uv[0]), float(uv[1])])
    page.mouse.click(box["x"] + x, box["y"] + y)


def label_frame(page, t: int) -> None:
    tail, tip = planted(t)
    click_image(page, tail)
    click_image(page, tip)
    wait_idle(page)


def test_label_two_keyframes_interpolate_and_resume(browser, tmp_path):
    video = make_video(tmp_path / "bench.mp4")
    out = tmp_path / "bench.labels.h5"
    ann = start_annotator(video, out, dish=DISH, background=True)
    try:
        page, errors = open_page(browser, ann.url)
        wait_frame_image(page, 0)
        assert page.locator("#snap").is_checked()  # a dish is known: the tip snaps to the needle's length
        label_frame(page, 0)
        for _ in range(10):
            page.keyboard.press("ArrowRight")
        assert page.evaluate("document.body.dataset.frame") == "10"
        wait_frame_image(page, 10)
        label_frame(page, 10)
        page.select_option("#category", "C")
        page.keyboard.press("t")  # a tissue polygon over the pink blob, closed with Enter
        for uv in ([196, 52], [252, 70], [262, 124], [224, 138], [190, 100]):
            click_image(page, uv)
        page.keyboard.press("Enter")
        page.keyboard.press("Escape")
        for _ in range(5):
            page.keyboard.press("ArrowLeft")
        wait_frame_image(page, 5)
        wait_idle(page)
        assert "interpolated" in page.locator("#fpBadge").inner_text()
        shot = tmp_path / "annotator.png"
        page.screenshot(path=str(shot))
        assert shot.stat().st_size > 20_000
        if os.environ.get("MSX_UPDATE_SCREENSHOT") == "1":
            docs = Path(__file__).resolve().parents[1] / "docs" / "annotator.png"
            docs.parent.mkdir(exist_ok=True)
            shutil.copyfile(shot, docs)
        assert errors == []
        page.close()

        L = read_labels(out)
        for k in (0, 10):
            tail, tip = planted(k)
            assert L.keyframe[k] and L.origin[k] == ORIGIN["manual"]
            np.testing.assert_allclose(L.tail_px[k], tail, atol=TOL_PX)
            np.testing.assert_allclose(L.tip_px[k], tip, atol=TOL_PX)
            assert np.hypot(*(L.tip_px[k] - L.tail_px[k])) == pytest.approx(LENGTH_PX)  # snapped on the server
        assert (L.origin[1:10] == ORIGIN["interpolated"]).all() and not L.keyframe[1:10].any()
        assert L.origin[11] == ORIGIN["unlabelled"]
        expected = L.copy()
        expected.origin[1:10] = ORIGIN["unlabelled"]
        interpolate_keyframes(expected, length_px=LENGTH_PX)
        np.testing.assert_allclose(L.tip_px[5], expected.tip_px[5], atol=1e-9)
        np.testing.assert_allclose(L.tail_px[5], planted(5)[0], atol=TOL_PX)
        np.testing.assert_allclose(L.tip_px[5], planted(5)[1], atol=TOL_PX)
        assert L.category == "C" and L.dish == DISH
        assert len(L.tissue) == 1 and L.tissue[0].first_frame == 0 and len(L.tissue[0].vertices_px) == 5
        np.testing.assert_allclose(L.tissue[0].vertices_px[0], [196, 52], atol=TOL_PX)
    finally:
        ann.close()

    ann = start_annotator(video, out, background=True)  # a restart, without --dish: it is in the file
    try:
        page, errors = open_page(browser, ann.url)
        assert page.evaluate("document.body.dataset.frame") == "5"  # where the person left off
        assert page.locator("#frameInput").input_value() == "5"
        rows = page.evaluate("window.msx.S.rows")
        np.testing.assert_allclose(rows[10][1:5], np.r_[L.tail_px[10], L.tip_px[10]], atol=1e-9)
        assert rows[5][8] == ORIGIN["interpolated"] and rows[10][7] is True
        assert page.locator("#category").input_value() == "C"
        assert "2 keyframes" in page.locator("#summary").inner_text()
        assert errors == []
        page.close()
    finally:
        ann.close()
    M = read_labels(out)
    np.testing.assert_array_equal(M.tip_px, L.tip_px)
    np.testing.assert_array_equal(M.origin, L.origin)


def test_keyboard_nudge_rotate_absent_undo(browser, tmp_path):
    video = make_video(tmp_path / "bench.mp4")
    out = tmp_path / "keys.labels.h5"
    ann = start_annotator(video, out, dish=DISH, background=True)
    try:
        page, errors = open_page(browser, ann.url)
        wait_frame_image(page, 0)
        label_frame(page, 0)
        before = read_labels(out)
        for _ in range(3):  # fast presses: queued edits coalesce, none is lost
            page.keyboard.press("d")
        page.keyboard.press("Shift+S")
        wait_idle(page)
        L = read_labels(out)
        np.testing.assert_allclose(L.tip_px[0], before.tip_px[0] + [3, 10], atol=1e-9)
        np.testing.assert_allclose(L.tail_px[0], before.tail_px[0], atol=1e-9)
        page.keyboard.press("Tab")
        page.keyboard.press("Tab")  # now the whole needle
        page.keyboard.press("a")
        page.keyboard.press("q")  # one degree counter-clockwise about the centre
        wait_idle(page)
        M = read_labels(out)
        np.testing.assert_allclose(M.center_px[0], L.center_px[0] - [1, 0], atol=1e-9)
        assert math.degrees(M.theta[0] - L.theta[0]) == pytest.approx(1.0, abs=1e-9)
        page.keyboard.press("ArrowRight")
        page.keyboard.press("n")
        wait_idle(page)
        assert read_labels(out).keyframe[1] and not read_labels(out).present[1]
        page.keyboard.press("Control+z")
        wait_idle(page)
        assert read_labels(out).origin[1] == ORIGIN["unlabelled"]
        page.keyboard.press("ArrowLeft")
        page.keyboard.press("]")  # the tip is hidden by tissue
        wait_idle(page)
        assert not read_labels(out).tip_visible[0] and read_labels(out).tail_visible[0]
        assert "hidden" in page.locator("#fpTip").inner_text()
        assert errors == []
        page.close()
    finally:
        ann.close()
