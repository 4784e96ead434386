"""Make ``docs/figures/pick.png``: the pick page on ``samples/facade.jpg`` with its points.

Needs Debian's ``chromium`` and ``chromium-driver`` and ``selenium`` (the test extra).
Run: ``python docs/make_pick_figure.py [OUT.png]``.
"""

from __future__ import annotations

import io
import shutil
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
SAMPLES = HERE.parent / "samples"
WINDOW = (1000, 660)


def main(out: Path) -> None:
    from PIL import Image
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service
    from selenium.webdriver.common.actions.action_builder import ActionBuilder
    from selenium.webdriver.support.ui import WebDriverWait

    from rectify.pick import open_session

    with tempfile.TemporaryDirectory() as tmp:
        for name in ("facade.jpg", "facade.csv"):
            shutil.copy(SAMPLES / name, Path(tmp) / name)
        server = open_session(Path(tmp) / "facade.jpg", Path(tmp) / "facade.csv", root=tmp)
        server.start()
        options = webdriver.ChromeOptions()
        options.binary_location = shutil.which("chromium")
        for arg in ("--headless=new", "--no-sandbox", "--disable-gpu",
                    f"--window-size={WINDOW[0]},{WINDOW[1]}", "--force-device-scale-factor=1"):
            options.add_argument(arg)
        driver = webdriver.Chrome(options=options, service=Service(shutil.which("chromedriver")))
        try:
            driver.set_window_size(*WINDOW)
            driver.get(server.url)
            idle = WebDriverWait(driver, 20, poll_frequency=0.02)
            idle.until(lambda d: d.execute_script("return window.pick && window.pick.idle()"))
            driver.execute_script("pick.setView(0.36, 20, 60)")
            # G1-BL, the point of the largest standardized residual, selected and hovered
            x, y = driver.execute_script("""
                const p = pick.S.points[2], [sx, sy] = pick.screenAt(p.image[0], p.image[1]);
                const r = document.getElementById('canvas').getBoundingClientRect();
                pick.select(2);
                return [Math.round(r.left + sx + 1), Math.round(r.top + sy + 1)];""")
            actions = ActionBuilder(driver)
            actions.pointer_action.move_to_location(x, y)
            actions.perform()
            idle.until(lambda d: d.execute_script("return window.pick.idle()"))
            png = driver.get_screenshot_as_png()
        finally:
            driver.quit()
            server.shutdown()
            server.server_close()
    picture = Image.open(io.BytesIO(png)).convert("RGB")
    # 160 colours without dithering: under 200 KB, the text and the photo still clear
    picture.quantize(colors=160, method=Image.Quantize.MEDIANCUT,
                     dither=Image.Dither.NONE).save(out, optimize=True)
    print(f"wrote {out} ({out.stat().st_size // 1024} KB)")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else HERE / "figures" / "pick.png")
