"""The replay page in a real headless Chromium: it shows the run a user saved, and responds.

Needs ``chromium`` and ``chromedriver`` on PATH (Debian: ``apt-get install chromium
chromium-driver``; ``.ci/run`` installs them) and ``selenium`` (the ``test`` extra).
Without the browser every test here is skipped with that reason.

``python tests/test_replay_browser.py [DIR]`` takes the screenshots of the docs
(``DIR/replay_circle.png``, ``DIR/replay_obstacles.png``; default ``docs/``)
with the same browser setup.
"""

from __future__ import annotations

import shutil
import sys
import tempfile
import time
from io import BytesIO
from pathlib import Path

import numpy as np
import pytest

from bvcnav.cli import main

#: The page's colours of moving, stuck and arrived robots (templates/replay.js, STATUS_COLORS).
STATUS_RGB = np.array([(0x3B, 0x7D, 0xD8), (0xE8, 0x59, 0x0C), (0x2F, 0x9E, 0x44)])
WINDOW = (1280, 800)


def _browser_paths() -> tuple[str, str] | None:
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    driver = shutil.which("chromedriver")
    return (chromium, driver) if chromium and driver else None


def start_browser(profile: str):
    """A headless Chromium driven by chromedriver: no network, no first-run, a fresh profile."""
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    paths = _browser_paths()
    assert paths is not None
    chromium, driver = paths
    options = webdriver.ChromeOptions()
    options.binary_location = chromium
    for flag in (
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-quic",
        "--no-first-run",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--force-device-scale-factor=1",
        f"--window-size={WINDOW[0]},{WINDOW[1]}",
        f"--user-data-dir={profile}",
    ):
        options.add_argument(flag)
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    return webdriver.Chrome(service=Service(driver), options=options)


@pytest.fixture(scope="module")
def browser(tmp_path_factory):
    if _browser_paths() is None:
        pytest.skip("chromium and chromedriver are not installed (Debian: apt-get install chromium chromium-driver)")
    driver = start_browser(str(tmp_path_factory.mktemp("chromium-profile")))
    yield driver
    driver.quit()


def _run(out: Path, *args: str) -> Path:
    """``bvcnav run ... --html`` as a user runs it; returns the result directory."""
    code = main(["run", *args, "--html", "--no-gif", "--quiet", "--out", str(out)])
    assert code == 0, f"the run reached every goal safely (exit {code})"
    return out


@pytest.fixture(scope="module")
def circle_dir(tmp_path_factory):
    return _run(tmp_path_factory.mktemp("runs") / "circle", "circle", "--n", "20")


@pytest.fixture(scope="module")
def obstacles_dir(tmp_path_factory):
    return _run(tmp_path_factory.mktemp("runs") / "obstacles", "obstacles", "--n", "12", "--seed", "1")


def open_page(driver, directory: Path) -> list[dict]:
    """Load ``directory/replay.html`` from disk; returns the browser log of the load."""
    driver.get_log("browser")  # drop entries of earlier pages
    driver.get((directory / "replay.html").resolve().as_uri())
    deadline = time.monotonic() + 30
    while not driver.execute_script("return Boolean(window.bvcReplay)"):
        assert time.monotonic() < deadline, "the page did not start"
        time.sleep(0.05)
    _settle(driver)
    return driver.get_log("browser")


def _settle(driver) -> None:
    """Wait for the pending animation frame, so that the canvas shows the current state."""
    driver.execute_async_script("const done = arguments[0]; requestAnimationFrame(() => requestAnimationFrame(done));")


def _set_slider(driver, k: int) -> None:
    """Move the time slider to step ``k`` the way a drag does: new value, then an ``input`` event."""
    driver.execute_script(
        "const s = document.getElementById('slider'); s.value = arguments[0];"
        "s.dispatchEvent(new Event('input', {bubbles: true}));",
        k,
    )
    _settle(driver)


def _pixels(driver) -> str:
    return driver.execute_script("return window.bvcReplay.snapshot()")  # both canvases, as seen


def _screen(driver, x: float, y: float) -> tuple[float, float]:
    return tuple(driver.execute_script("return window.bvcReplay.worldToScreen(arguments[0], arguments[1])", x, y))


def _canvas_size(driver) -> tuple[float, float]:
    r = driver.execute_script(
        "const r = document.getElementById('view').getBoundingClientRect(); return [r.width, r.height]"
    )
    return float(r[0]), float(r[1])


def _offset_from_centre(driver, sx: float, sy: float) -> tuple[int, int]:
    """Selenium 4 offsets pointer moves from the element's centre."""
    w, h = _canvas_size(driver)
    return round(sx - w / 2), round(sy - h / 2)


def _trajectory(directory: Path) -> np.ndarray:
    with np.load(directory / "trajectory.npz") as saved:
        return saved["positions"]


# --------------------------------------------------------------------- tests


@pytest.mark.parametrize("run", ["circle_dir", "obstacles_dir"])
def test_page_loads_from_disk_without_console_errors(browser, run, request):
    directory = request.getfixturevalue(run)
    log = open_page(browser, directory)
    assert [e for e in log if e["level"] in ("SEVERE", "WARNING")] == [], log
    positions = _trajectory(directory)
    page = browser.execute_script("const r = window.bvcReplay; return [r.n, r.steps, r.statusAt(r.steps)]")
    assert page[:2] == [positions.shape[1], len(positions) - 1]
    assert set(page[2]) == {2}, "every robot is shown arrived at the last step (the run succeeded)"


@pytest.mark.parametrize("run", ["circle_dir", "obstacles_dir"])
def test_slider_step_shows_the_trajectory_at_that_step(browser, run, request):
    from selenium.webdriver.common.by import By
    from selenium.webdriver.common.keys import Keys

    directory = request.getfixturevalue(run)
    open_page(browser, directory)
    positions = _trajectory(directory)
    n, steps = positions.shape[1], len(positions) - 1
    for k in (0, steps // 3, steps):
        _set_slider(browser, k)
        shown = np.array(browser.execute_script("return window.bvcReplay.positionsAt()")).reshape(n, 2)
        np.testing.assert_allclose(shown, positions[k], rtol=2e-7, atol=0)  # float32 of the saved float64
        assert browser.find_element(By.ID, "counter").text.startswith(f"step {k} / {steps}")
    _set_slider(browser, steps // 3)
    browser.find_element(By.ID, "slider").send_keys(Keys.ARROW_RIGHT, Keys.ARROW_RIGHT)  # keyboard stepping
    _settle(browser)
    assert browser.execute_script("return window.bvcReplay.step") == steps // 3 + 2
    shown = np.array(browser.execute_script("return window.bvcReplay.positionsAt()")).reshape(n, 2)
    np.testing.assert_allclose(shown, positions[steps // 3 + 2], rtol=2e-7, atol=0)


@pytest.mark.parametrize(
    ("run", "layer"), [("circle_dir", "cells"), ("obstacles_dir", "cells"), ("obstacles_dir", "obstacles")]
)
def test_toggling_a_layer_changes_the_drawing_and_back(browser, run, layer, request):
    from selenium.webdriver.common.by import By

    open_page(browser, request.getfixturevalue(run))
    _set_slider(browser, 5)
    before = _pixels(browser)
    box = browser.find_element(By.ID, f"show-{layer}")
    assert box.is_selected()
    box.click()
    _settle(browser)
    assert browser.execute_script("return window.bvcReplay.layers")[layer] is False
    hidden = _pixels(browser)
    assert hidden != before, f"hiding {layer} changes the canvas"
    box.click()
    _settle(browser)
    assert _pixels(browser) == before, f"showing {layer} again restores the same picture"


def test_screenshot_is_not_blank_and_shows_each_robot_where_it_is(browser, circle_dir):
    from PIL import Image
    from selenium.webdriver.common.by import By

    open_page(browser, circle_dir)
    positions = _trajectory(circle_dir)
    from bvcnav.io import load_result
    from bvcnav.viz.replay import step_status

    codes, _ = step_status(load_result(circle_dir))
    k = int(np.argmax([len(set(c)) * 1000 + (c == 1).sum() for c in codes]))  # most kinds, most stuck
    _set_slider(browser, k)
    status = browser.execute_script("return window.bvcReplay.statusAt()")
    assert status == codes[k].tolist()
    image = np.asarray(Image.open(BytesIO(browser.find_element(By.ID, "view").screenshot_as_png)).convert("RGB"))
    w, h = _canvas_size(browser)
    assert image.shape[:2] == (round(h), round(w))
    assert (image != 255).any(axis=2).mean() > 0.02, "the canvas is not blank"
    assert len(np.unique(image.reshape(-1, 3), axis=0)) > 20
    assert {0, 1} <= set(status), "this step has moving and stuck robots, so both colours are checked"
    for i, (x, y) in enumerate(positions[k]):
        sx, sy = _screen(browser, x, y)
        assert 0 <= sx < w and 0 <= sy < h, "every robot is in view"
        pixel = image[int(sy), int(sx)].astype(int)
        # the robot's disc, in its status colour, is drawn at its position
        assert np.abs(pixel - STATUS_RGB[status[i]]).max() <= 12, (i, status[i], pixel)


def test_click_on_a_robot_shows_its_id_and_true_distances(browser, circle_dir):
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.by import By

    open_page(browser, circle_dir)
    positions = _trajectory(circle_dir)
    k, i = len(positions) // 2, 7
    _set_slider(browser, k)
    sx, sy = _screen(browser, *positions[k, i])
    canvas = browser.find_element(By.ID, "view")
    dx, dy = _offset_from_centre(browser, sx, sy)
    ActionChains(browser).move_to_element_with_offset(canvas, dx, dy).perform()
    _settle(browser)
    assert browser.find_element(By.ID, "tip").text.startswith(f"robot {i} ")  # hover names it
    ActionChains(browser).move_to_element_with_offset(canvas, dx, dy).click().perform()
    _settle(browser)
    assert browser.execute_script("return window.bvcReplay.selected") == i
    info = browser.find_element(By.ID, "info").text
    assert info.splitlines()[0] == f"robot {i}"
    p = positions[k]
    gaps = np.linalg.norm(p - p[i], axis=1)
    gaps[i] = np.inf
    nearest = float(info.split("nearest")[1].split("m")[0])
    assert nearest == pytest.approx(gaps.min(), abs=1e-3)
    assert nearest >= 0.4 - 1e-3, "the page shows the robot >= 2 r_s from its nearest neighbour"
    # a click on empty space clears the selection
    ex, ey = _screen(browser, *(p.min(axis=0) - 5.0))
    ActionChains(browser).move_to_element_with_offset(canvas, *_offset_from_centre(browser, ex, ey)).click().perform()
    _settle(browser)
    assert browser.execute_script("return window.bvcReplay.selected") == -1


def test_wheel_zoom_keeps_the_robot_under_the_cursor(browser, circle_dir):
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.actions.wheel_input import ScrollOrigin
    from selenium.webdriver.common.by import By

    open_page(browser, circle_dir)
    positions = _trajectory(circle_dir)
    x, y = positions[0, 3]
    sx, sy = _screen(browser, x, y)
    other = _screen(browser, *positions[0, 13])
    origin = ScrollOrigin.from_element(browser.find_element(By.ID, "view"), *_offset_from_centre(browser, sx, sy))
    ActionChains(browser).scroll_from_origin(origin, 0, -400).perform()  # wheel up: zoom in
    _settle(browser)
    zx, zy = _screen(browser, x, y)
    assert (zx, zy) == pytest.approx((round(sx), round(sy)), abs=1.5), "the point under the cursor stays put"
    zoomed = _screen(browser, *positions[0, 13])
    ratio = np.hypot(zoomed[0] - zx, zoomed[1] - zy) / np.hypot(other[0] - sx, other[1] - sy)
    assert ratio > 1.3, "distances on screen grow"


def test_play_runs_to_the_last_step_with_everyone_arrived(browser, circle_dir):
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import Select

    open_page(browser, circle_dir)
    steps = len(_trajectory(circle_dir)) - 1
    Select(browser.find_element(By.ID, "speed")).select_by_value("200")
    browser.find_element(By.ID, "play").click()
    deadline = time.monotonic() + 30
    while browser.execute_script("return window.bvcReplay.playing"):
        assert time.monotonic() < deadline, "playback ended"
        time.sleep(0.1)
    _settle(browser)
    assert browser.execute_script("return window.bvcReplay.step") == steps
    n = browser.execute_script("return window.bvcReplay.n")
    assert f"arrived {n}" in browser.find_element(By.ID, "legend").text
    assert browser.find_element(By.ID, "play").text == "play"


# --------------------------------------------------------------------- docs screenshots


def take_doc_screenshots(directory: Path) -> list[Path]:
    """The README's pictures: the 100-robot circle mid-run and a regions + obstacles run, one robot selected."""
    from PIL import Image

    directory.mkdir(parents=True, exist_ok=True)
    written = []
    with tempfile.TemporaryDirectory() as tmp:
        driver = start_browser(str(Path(tmp) / "profile"))
        try:
            # the circle zoomed into the jam at the center region; the obstacle field whole, with targets
            for name, args, step, robot, box, targets in (
                ("circle", ["circle"], 170, 12, [[-6.5, -5.0], [6.5, 5.0]], False),
                ("obstacles", ["obstacles"], 60, 4, None, True),
            ):
                run = _run(Path(tmp) / name, *args)
                open_page(driver, run)
                _set_slider(driver, step)
                driver.execute_script(
                    "const r = window.bvcReplay; r.setLayer('targets', arguments[1]); r.select(arguments[0]);"
                    "if (arguments[2]) r.showBox(arguments[2]);",
                    robot,
                    targets,
                    box,
                )
                _settle(driver)
                path = directory / f"replay_{name}.png"
                png = Image.open(BytesIO(driver.get_screenshot_as_png())).convert("RGB")
                png.quantize(colors=256, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE).save(
                    path, optimize=True
                )
                written.append(path)
        finally:
            driver.quit()
    return written


if __name__ == "__main__":
    if _browser_paths() is None:
        sys.exit("chromium and chromedriver are not installed (Debian: apt-get install chromium chromium-driver)")
    for p in take_doc_screenshots(Path(sys.argv[1] if len(sys.argv) > 1 else "docs")):
        print(p)


def test_differential_drive_runs_show_their_headings(browser, tmp_path, circle_dir):
    """A diff-drive run's page carries the recorded headings and draws them without errors."""
    import numpy as np

    from bvcnav.io import load_result

    toml = tmp_path / "dd.toml"
    toml.write_text(
        'name = "dd"\nkinematics = "diff_drive"\nmax_steps = 400\n'
        "[[robots]]\nstart = [-3.0, 0.0]\ngoal = [3.0, 0.5]\n"
        "[[robots]]\nstart = [3.0, 0.0]\ngoal = [-3.0, -0.5]\n"
    )
    out = _run(tmp_path / "dd", str(toml))
    log = open_page(browser, out)
    assert not [e for e in log if e["level"] in ("SEVERE", "WARNING")], log
    assert browser.execute_script("return window.bvcReplay.hasHeadings")
    headings = load_result(out).headings
    k = 7
    _set_slider(browser, k)
    got = [browser.execute_script("return window.bvcReplay.heading(arguments[0], arguments[1])", k, i) for i in (0, 1)]
    np.testing.assert_allclose(got, headings[k], atol=1e-6)
    open_page(browser, circle_dir)
    assert not browser.execute_script("return window.bvcReplay.hasHeadings")


def test_thinned_runs_show_true_step_numbers(browser, tmp_path):
    """``--record-every 5``: the page's rows are every 5th step; the counter shows the true step."""
    from selenium.webdriver.common.by import By

    out = _run(tmp_path / "thin", "circle", "--n", "12", "--record-every", "5")
    log = open_page(browser, out)
    assert not [e for e in log if e["level"] in ("SEVERE", "WARNING")], log
    with np.load(out / "trajectory.npz") as saved:
        steps, positions = saved["steps"], saved["positions"]
    assert len(steps) == len(positions) and np.all(np.diff(steps)[:-1] == 5)
    rows = len(positions) - 1
    for k in (0, 3, rows):
        _set_slider(browser, k)
        shown = np.array(browser.execute_script("return window.bvcReplay.positionsAt()")).reshape(-1, 2)
        np.testing.assert_allclose(shown, positions[k], rtol=2e-7, atol=0)
        assert browser.find_element(By.ID, "counter").text.startswith(f"step {steps[k]} / {steps[-1]}")
    page = browser.execute_script("const r = window.bvcReplay; return r.statusAt(r.steps)")
    assert set(page) == {2}, "every robot is shown arrived at the last recorded step"
