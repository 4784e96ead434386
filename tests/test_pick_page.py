"""The pick page in a real headless Chromium (Debian's chromium and chromium-driver, Selenium).

One browser for the module, a small fixed window at a device pixel ratio of 1; every wait
is for a condition the page reports (``pick.idle()``: the overview and the view's tiles
drawn, no request to the server unanswered), never for a time.
"""

import json
import os
import shutil
import tempfile
from pathlib import Path

import cv2
import numpy as np
import pytest

from rectify import points as points_io
from rectify.pick import PickServer, PickSession

SAMPLES = Path(__file__).resolve().parent.parent / "samples"
WINDOW = (1200, 760)
INSTALL = ("the page tests need Chromium and its driver: `apt-get install -y chromium "
           "chromium-driver` (Debian) and `pip install selenium`")


def _find(*names):
    for name in names:
        found = shutil.which(name)
        if found:
            return found
    pytest.fail(f"{' or '.join(names)} not found: {INSTALL}", pytrace=False)


def _browser_env() -> tuple[dict, str | None]:
    """The environment of the driver and the browser, and the folder made for it (or None).
    Chromium puts Unix sockets in TMPDIR, and a socket's path must fit in 108 bytes: a long
    TMPDIR is replaced by a new folder in a short temporary folder of the system's."""
    if len(tempfile.gettempdir()) <= 48:
        return dict(os.environ), None
    base = next((d for d in ("/tmp", "/var/tmp", "/dev/shm")
                 if os.path.isdir(d) and os.access(d, os.W_OK)), None)
    if base is None:
        pytest.fail(f"TMPDIR {tempfile.gettempdir()!r} is too long for Chromium's sockets and "
                    "no short temporary folder is writable", pytrace=False)
    short = tempfile.mkdtemp(prefix="rectify-chromium-", dir=base)
    return {**os.environ, "TMPDIR": short}, short


@pytest.fixture(scope="module")
def driver():
    try:
        from selenium import webdriver
        from selenium.webdriver.chrome.service import Service
    except ImportError:
        pytest.fail(f"selenium is not installed: {INSTALL}", pytrace=False)
    options = webdriver.ChromeOptions()
    options.binary_location = _find("chromium", "chromium-browser")
    for arg in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                f"--window-size={WINDOW[0]},{WINDOW[1]}", "--force-device-scale-factor=1",
                "--disable-extensions", "--no-first-run"):
        options.add_argument(arg)
    # the driver's path is given: Selenium Manager, which would look for one online, never runs
    env, short = _browser_env()
    try:
        browser = webdriver.Chrome(options=options, service=Service(
            _find("chromedriver", "chromium.chromedriver"), env=env))
        browser.set_window_size(*WINDOW)
        yield browser
        browser.quit()
    finally:
        if short is not None:
            shutil.rmtree(short, ignore_errors=True)


def _serve(session):
    server = PickServer(session)
    server.start()
    return server


@pytest.fixture(scope="module")
def facade(tmp_path_factory):
    root = tmp_path_factory.mktemp("page")
    shutil.copy(SAMPLES / "facade.jpg", root / "facade.jpg")
    server = _serve(PickSession(root / "facade.jpg", root=root))
    yield server, root
    server.shutdown()
    server.server_close()


@pytest.fixture(scope="module")
def grid(tmp_path_factory):
    """A 64 x 48 grey PNG whose one red pixel is at col 10, row 20."""
    root = tmp_path_factory.mktemp("grid")
    pixels = np.full((48, 64, 3), 90, np.uint8)
    pixels[20, 10] = (0, 0, 255)  # BGR red
    cv2.imwrite(str(root / "grid.png"), pixels)
    server = _serve(PickSession(root / "grid.png", root=root))
    yield server, root
    server.shutdown()
    server.server_close()


def wait(driver, script="return window.pick && window.pick.idle()", timeout=15):
    from selenium.webdriver.support.ui import WebDriverWait

    return WebDriverWait(driver, timeout, poll_frequency=0.02).until(
        lambda d: d.execute_script(script))


def open_page(driver, server):
    driver.get(server.url)
    wait(driver)


def canvas_origin(driver):
    rect = driver.execute_script(
        "const r = document.getElementById('canvas').getBoundingClientRect();"
        "return [r.left, r.top, r.width, r.height];")
    assert rect[0] == int(rect[0]) and rect[1] == int(rect[1]), rect  # integer CSS pixels
    return rect


def pointer(driver, path, *, press=True):
    """Move the mouse through viewport points ``path`` by W3C actions in integer CSS pixels,
    pressed at the first and released at the last unless not ``press``."""
    from selenium.webdriver.common.actions.action_builder import ActionBuilder

    actions = ActionBuilder(driver)
    actions.pointer_action.move_to_location(*path[0])
    if press:
        actions.pointer_action.pointer_down()
    for point in path[1:]:
        actions.pointer_action.move_to_location(*point)
    if press:
        actions.pointer_action.pointer_up()
    actions.perform()


def points(driver):
    return driver.execute_script("return window.pick.S.points")


def table(driver):
    """Each row's fields and computed cells, as the table holds them (full precision)."""
    return driver.execute_script("""
        return [...document.querySelectorAll('#points tbody tr')].map((tr) => {
          const v = (c) => JSON.parse(tr.querySelector('td.' + c).dataset.value);
          return {name: tr.dataset.name, col: v('col'), row: v('row'), residual: v('res'),
                  standardized: v('std'), leave_one_out: v('loo'), flag: v('flag')};
        });""")


def type_keys(driver, *keys):
    from selenium.webdriver.common.action_chains import ActionChains

    ActionChains(driver).send_keys(*keys).perform()


def test_a_click_at_a_pixel_centre_is_that_pixel(driver, grid):
    server, _ = grid
    open_page(driver, server)
    driver.execute_script("pick.setView(4, 0, 0)")  # image corner at the canvas corner
    wait(driver)
    left, top, _, _ = canvas_origin(driver)
    # pixel (col 10, row 20) spans canvas x 40..44, y 80..84 at zoom 4: red there only
    red = driver.execute_script("""
        const c = document.getElementById('canvas').getContext('2d');
        const at = (x, y) => Array.from(c.getImageData(x, y, 1, 1).data.slice(0, 3));
        return [[40, 80], [43, 83], [39, 80], [44, 83], [40, 79], [43, 84], [82, 42]]
          .map(([x, y]) => at(x, y));""")
    assert red[:2] == [[255, 0, 0]] * 2, red
    assert all(rgb == [90, 90, 90] for rgb in red[2:]), red
    pointer(driver, [(left + 42, top + 82)])  # the centre of the red pixel
    wait(driver)
    assert [p["image"] for p in points(driver)] == [[10.0, 20.0]]
    assert table(driver)[0]["col"] == 10.0 and table(driver)[0]["row"] == 20.0
    # the new point's name is focused, its object fields next
    assert driver.execute_script("return document.activeElement.dataset.field") == "name"


def test_survey_coordinates_are_matched_by_name(driver, grid):
    server, root = grid
    left, top, _, _ = canvas_origin(driver)
    for x, y in ((162, 22), (202, 22), (202, 162), (162, 162)):
        type_keys(driver, "\ue00c")  # Escape: out of the name field
        pointer(driver, [(left + x, top + y)])
        wait(driver)
    names = [p["name"] for p in points(driver)]
    assert names == ["P1", "P2", "P3", "P4", "P5"]
    (root / "survey.csv").write_text("name,x,y\nP2,0,1\nP3,1,1\nP4,1,0\nP5,0,0\nQ9,5,5\n")
    driver.find_element("id", "survey").send_keys(str(root / "survey.csv"))
    wait(driver, "return window.pick.S.report !== null && window.pick.idle()")
    rows = {r["name"]: r for r in table(driver)}
    assert rows["P1"]["flag"] == "no x, y"  # P1 is not in the survey
    assert [p["object"] for p in points(driver)][1:] == [[0, 1], [1, 1], [1, 0], [0, 0]]
    assert "not in it: P1" in driver.find_element("id", "status").text
    # four points: an exact fit, residuals zero
    assert all(abs(v) < 1e-6 for name in ("P2", "P3") for v in rows[name]["residual"])


def _solve_json(path: Path) -> dict:
    from typer.testing import CliRunner

    from rectify.cli.app import app

    old = os.getcwd()
    os.chdir(path.parent)
    try:
        result = CliRunner().invoke(app, ["solve", "--json", path.name])
    finally:
        os.chdir(old)
    assert result.exit_code == 0, result.output
    return json.loads(result.stdout)


#: Six of the sample's points (their names, image and object coordinates in facade.csv).
SIX = ("D-BL", "G1-BL", "G5-BR", "1F1-TL", "2F1-TL", "2F5-TR")


def test_pick_type_save_and_drag_on_the_facade(driver, facade):
    from selenium.webdriver.common.keys import Keys

    server, root = facade
    open_page(driver, server)
    driver.execute_script("pick.setView(0.5, 0, 0)")
    wait(driver)
    left, top, width, height = canvas_origin(driver)
    truth = points_io.read(SAMPLES / "facade.csv")
    clicked = []
    for name in SIX:
        col, row = truth.image[truth.names.index(name)]
        x, y = round((col + 0.5) * 0.5), round((row + 0.5) * 0.5)
        assert x < width and y < height
        pointer(driver, [(left + x, top + y)])
        wait(driver, "return document.activeElement.dataset.field === 'name'")
        obj = truth.object[truth.names.index(name)]
        type_keys(driver, Keys.TAB, repr(float(obj[0])), Keys.TAB, repr(float(obj[1])),
                  Keys.ESCAPE)
        clicked.append([x / 0.5 - 0.5, y / 0.5 - 0.5])  # screen → image, by hand
        wait(driver)
    assert [p["image"] for p in points(driver)] == clicked
    assert len(driver.execute_script("return pick.S.report.points")) == 6

    save_as(driver, "picked.points")
    saved = root / "picked.points"
    expected = _solve_json(saved)
    rows = table(driver)
    for row, want in zip(rows, expected["points"], strict=True):
        for key in ("residual", "standardized", "leave_one_out"):
            np.testing.assert_allclose(row[key], want[key], rtol=0, atol=1e-9)
    stats = driver.find_element("id", "stats")
    assert abs(json.loads(stats.get_attribute("data-rms")) - expected["rms"]) < 1e-9
    assert abs(json.loads(stats.get_attribute("data-sigma0")) - expected["sigma0"]) < 1e-9
    back = points_io.read(saved)
    page = points(driver)
    assert back.names == tuple(p["name"] for p in page)
    assert back.image.tolist() == [p["image"] for p in page]
    assert back.object.tolist() == [p["object"] for p in page]
    assert back.enabled.tolist() == [p["enabled"] for p in page]

    # drag the third point 6 screen pixels right and 4 up: 12 and -8 image pixels
    x, y = (round((c + 0.5) * 0.5) for c in clicked[2])
    before = table(driver)[2]["residual"]
    pointer(driver, [(left + x, top + y), (left + x + 3, top + y - 2), (left + x + 6, top + y - 4)])
    wait(driver)
    assert points(driver)[2]["image"] == [clicked[2][0] + 12, clicked[2][1] - 8]
    after = table(driver)[2]["residual"]
    assert np.hypot(*after) > np.hypot(*before) + 2  # it moved away from the fit

    pointer(driver, [(left + width + 5, top + 5)], press=False)  # off the canvas
    wait(driver, "return document.getElementById('loupe').classList.contains('off')")
    png = driver.get_screenshot_as_png()
    if os.environ.get("RECTIFY_PICK_SCREENSHOT"):  # the figure of docs/pick.md
        Path(os.environ["RECTIFY_PICK_SCREENSHOT"]).write_bytes(png)
    shot = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
    view = shot[int(top):int(top + height), int(left):int(left + min(width, 800))]
    assert view.std() > 20  # not blank
    # the view shows the photograph: the image at half size, correlated with what is drawn
    half = cv2.resize(cv2.imread(str(SAMPLES / "facade.jpg")), (800, 600),
                      interpolation=cv2.INTER_AREA)[:view.shape[0], :view.shape[1]]
    h = min(view.shape[0], half.shape[0])
    a = cv2.cvtColor(view[:h], cv2.COLOR_BGR2GRAY).astype(float).ravel()
    b = cv2.cvtColor(half[:h], cv2.COLOR_BGR2GRAY).astype(float).ravel()
    shifted = cv2.cvtColor(np.roll(half[:h], 6, axis=1), cv2.COLOR_BGR2GRAY).astype(float)
    right, wrong = np.corrcoef(a, b)[0, 1], np.corrcoef(a, shifted.ravel())[0, 1]
    assert right > 0.9 and right > wrong + 0.05, (right, wrong)
    assert driver.execute_script("return document.getElementById('preview').naturalWidth") > 0


def save_as(driver, name):
    field = driver.find_element("id", "save-path")
    field.clear()
    field.send_keys(name)
    driver.find_element("id", "save").click()
    wait(driver, "return document.getElementById('status').textContent.startsWith('saved') ||"
                 " !document.getElementById('confirm').hidden")


def test_keys_disable_delete_undo_and_confirm_before_replacing(driver, facade):
    from selenium.webdriver.common.keys import Keys

    server, root = facade
    driver.execute_script("document.getElementById('canvas').focus()")
    type_keys(driver, "n")  # the next point: the one after the point dragged
    i = driver.execute_script("return pick.S.selected")
    assert i == 3
    type_keys(driver, "e")
    wait(driver)
    assert points(driver)[i]["enabled"] is False
    assert table(driver)[i]["flag"] == "check"
    assert driver.execute_script("return pick.S.report.points")[i]["enabled"] is False
    type_keys(driver, "u")
    wait(driver)
    assert points(driver)[i]["enabled"] is True
    type_keys(driver, Keys.DELETE)
    wait(driver)
    assert len(points(driver)) == 5
    from selenium.webdriver.common.action_chains import ActionChains

    ActionChains(driver).key_down(Keys.CONTROL).send_keys("z").key_up(Keys.CONTROL).perform()
    wait(driver)
    assert len(points(driver)) == 6
    (root / "other.csv").write_text("kept\n")
    save_as(driver, "other.csv")
    assert (root / "other.csv").read_text() == "kept\n"  # asked first
    driver.find_element("id", "confirm-yes").click()
    wait(driver, "return document.getElementById('status').textContent.startsWith('saved')")
    assert points_io.read(root / "other.csv").n == 6
