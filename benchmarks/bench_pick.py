"""How the pick page's server keeps up on a 24 MP photograph.

A synthetic 6000 x 4000 JPEG (quality 90, seeded texture) in a temporary folder, served by
``rectify.pick`` in a child process as ``rectify pick`` serves it; every request over
loopback with keep-alive, as a browser sends them. Measured:

- start-up: from starting the process until it printed its address (imports, the header,
  the overview's reduced decode);
- first view: from then until the page, its script and style, ``/api/state`` and the
  overview have all been answered (what the page needs to show the image);
- full resolution: until the first level-0 tile is answered (the background decode);
- tiles: ``--tiles`` random tiles of each level 0 to 3 (each tile once), p50 and p95;
- edits: ``PUT /api/points`` with 12 points (the fit report), and ``GET /api/preview``
  at 512 px, p50 and p95 of ``--edits`` each;
- in headless Chromium, when selenium and Debian's chromium and chromium-driver are
  there: from the navigation until the overview is drawn and until the first view has
  settled (``pick.idle()``), and from a jump to pixels 1:1 until those tiles are drawn;
- memory: the server's resident set (``VmRSS``) after each stage and its peak
  (``VmHWM``), against the decoded image's bytes (6000 · 4000 · 3), and the same for a
  server of a 600 x 400 photo after the same kinds of requests (the baseline: the
  interpreter and the code without the image). The full image is decoded by a child
  process (``rectify/pick/tiles.py``), whose own peak is not the server's.

Linux (``/proc``). Run: ``python benchmarks/bench_pick.py [--tiles 200] [--edits 30]``.
"""

from __future__ import annotations

import argparse
import http.client
import json
import random
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

W, H = 6000, 4000
SERVER = """
import sys
from rectify.pick import open_session
server = open_session(sys.argv[1], output="picked.csv", root=sys.argv[2])
print(server.url, flush=True)
server.serve_forever()
"""
def make_photo(path: Path, w: int = W, h: int = H) -> None:
    import cv2
    import numpy as np

    rng = np.random.default_rng(24)
    small = rng.integers(0, 256, (h // 50, w // 50, 3), dtype=np.uint8)
    texture = cv2.resize(small, (w, h), interpolation=cv2.INTER_CUBIC)
    noise = rng.normal(0, 12, (h, w, 1)).astype(np.float32)
    pixels = np.clip(texture.astype(np.float32) + noise, 0, 255).astype(np.uint8)
    cv2.imwrite(str(path), pixels, [cv2.IMWRITE_JPEG_QUALITY, 90])


def memory(pid: int) -> dict[str, int]:
    fields = {}
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        key, _, value = line.partition(":")
        if key in ("VmRSS", "VmHWM"):
            fields[key] = int(value.split()[0]) * 1024
    return fields


class Client:
    def __init__(self, port: int, token: str):
        self.conn = http.client.HTTPConnection("127.0.0.1", port, timeout=120)
        self.token = token
        self.url = f"http://127.0.0.1:{port}/?token={token}"

    def get(self, path: str, method: str = "GET", body=None) -> tuple[int, bytes, float]:
        start = time.perf_counter()
        data = None if body is None else json.dumps(body).encode()
        self.conn.request(method, path, body=data, headers={"X-Rectify-Token": self.token})
        resp = self.conn.getresponse()
        content = resp.read()
        return resp.status, content, time.perf_counter() - start


def percentiles(times: list[float]) -> str:
    ms = sorted(t * 1000 for t in times)
    p95 = ms[min(len(ms) - 1, round(0.95 * (len(ms) - 1)))]
    return f"p50 {statistics.median(ms):7.1f} ms  p95 {p95:7.1f} ms  (n={len(ms)})"


def edit_points() -> list[dict]:
    """12 points of a façade 12 m x 8 m seen obliquely, 1 px of seeded noise."""
    rng = random.Random(7)
    pts = []
    for k in range(12):
        x, y = 1 + (k % 4) * 3.3, 1 + (k // 4) * 3.0
        w = 1 + 0.02 * x
        col, row = (400 + 420 * x) / w + rng.gauss(0, 1), (3600 - 410 * y) / w + rng.gauss(0, 1)
        pts.append({"name": f"P{k + 1}", "image": [col, row], "object": [x, y]})
    return pts


def first_view(client: Client) -> tuple[float, dict]:
    start = time.perf_counter()
    _, page, _ = client.get("/")
    assert b"pick.js" in page
    client.get("/static/pick.js")
    client.get("/static/pick.css")
    _, state, _ = client.get("/api/state")
    status, overview, _ = client.get("/api/overview")
    assert status == 200 and len(overview) > 1000
    return time.perf_counter() - start, json.loads(state)


def tiles(client: Client, count: int) -> dict[int, list[float]]:
    rng = random.Random(1)
    times = {}
    for level in range(4):
        span = 256 * 2 ** level
        cells = [(c, r) for c in range(-(-W // span)) for r in range(-(-H // span))]
        chosen = rng.sample(cells, min(count, len(cells)))
        times[level] = []
        for col, row in chosen:
            status, _, t = client.get(f"/api/tile?level={level}&col={col}&row={row}")
            assert status == 200
            times[level].append(t)
    return times


def start(photo: Path, folder: str) -> tuple[subprocess.Popen, Client, float]:
    started = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-c", SERVER, str(photo), folder],
                            stdout=subprocess.PIPE, text=True)
    url = proc.stdout.readline().strip()
    port = int(url.split(":")[2].split("/")[0])
    return proc, Client(port, url.split("token=")[1]), time.perf_counter() - started


def baseline_memory(folder: Path, edits: int) -> dict[str, int]:
    """The server's memory on a 0.24 MP photo after the same kinds of requests: the
    interpreter and the code, without the image."""
    photo = folder / "small.jpg"
    make_photo(photo, 600, 400)
    proc, client, _ = start(photo, str(folder))
    try:
        first_view(client)
        client.get("/api/tile?level=0&col=0&row=0")
        for _ in range(edits):
            client.get("/api/points", "PUT", {"points": [
                {**p, "image": [p["image"][0] / 10, p["image"][1] / 10]}
                for p in edit_points()]})
            client.get("/api/preview?width=512")
        return memory(proc.pid)
    finally:
        proc.terminate()
        proc.wait()


def browser_view(url: str) -> dict[str, float] | None:
    """In headless Chromium (if selenium, chromium and chromedriver are there): from the
    navigation to the overview drawn, to the whole first view settled, and from a jump to
    pixels 1:1 in the middle of the photo until its full-resolution tiles are drawn."""
    import shutil

    try:
        from selenium import webdriver
        from selenium.webdriver.chrome.service import Service
        from selenium.webdriver.support.ui import WebDriverWait
    except ImportError:
        return None
    browser, driver = shutil.which("chromium"), shutil.which("chromedriver")
    if not (browser and driver):
        return None
    options = webdriver.ChromeOptions()
    options.binary_location = browser
    for arg in ("--headless=new", "--no-sandbox", "--disable-gpu", "--window-size=1200,760",
                "--force-device-scale-factor=1"):
        options.add_argument(arg)
    page = webdriver.Chrome(options=options, service=Service(driver))
    until = WebDriverWait(page, 30, poll_frequency=0.005).until
    try:
        page.get("about:blank")
        start = time.perf_counter()
        page.get(url)
        until(lambda d: d.execute_script("return !!(window.pick && window.pick.S.ready)"))
        drawn = time.perf_counter() - start
        until(lambda d: d.execute_script("return window.pick.idle()"))
        settled = time.perf_counter() - start
        start = time.perf_counter()
        page.execute_script(f"pick.setView(1, {W / 2 - 360}, {H / 2 - 280})")
        until(lambda d: d.execute_script("return window.pick.idle()"))
        return {"overview drawn": drawn, "first view settled": settled,
                "1:1 tiles drawn": time.perf_counter() - start}
    finally:
        page.quit()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tiles", type=int, default=200, help="tiles per level")
    parser.add_argument("--edits", type=int, default=30, help="fits and previews")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        photo = Path(tmp) / "photo.jpg"
        make_photo(photo)
        print(f"photo: {W} x {H} JPEG, {photo.stat().st_size / 1e6:.1f} MB")
        proc, client, up = start(photo, tmp)
        try:
            view, state = first_view(client)
            _, _, full = client.get("/api/tile?level=0&col=0&row=0")
            full += view
            print(f"start-up until the address is printed: {up * 1000:7.1f} ms")
            print(f"first view (page, script, style, state, overview "
                  f"{state['image']['overview']['width']} px): {view * 1000:7.1f} ms")
            print(f"first full-resolution tile, from the page's opening: {full * 1000:7.1f} ms")
            stages = {"first view": memory(proc.pid)}
            for level, times in tiles(client, args.tiles).items():
                print(f"tiles level {level} (scale {2 ** level}): {percentiles(times)}")
            stages["tiles"] = memory(proc.pid)
            body = {"points": edit_points()}
            fits = [client.get("/api/points", "PUT", body)[2] for _ in range(args.edits)]
            print(f"PUT /api/points, 12 points: {percentiles(fits)}")
            stages["fits"] = memory(proc.pid)
            previews = [client.get("/api/preview?width=512")[2] for _ in range(args.edits)]
            print(f"GET /api/preview?width=512: {percentiles(previews)}")
            stages["previews"] = mem = memory(proc.pid)
            seen = browser_view(client.url)
            base = baseline_memory(Path(tmp), args.edits)
        finally:
            proc.terminate()
            proc.wait()
    if seen is None:
        print("in the browser: not measured (needs selenium, chromium and chromedriver)")
    else:
        print("in headless Chromium: " + ", ".join(f"{k} {v * 1000:.0f} ms"
                                                   for k, v in seen.items()))
    decoded = W * H * 3
    print("server RSS after " + ", ".join(f"{k} {v['VmRSS'] / 2**20:.1f} MiB"
                                          for k, v in stages.items()))
    print(f"decoded image: {decoded / 2**20:.1f} MiB")
    print(f"server RSS {mem['VmRSS'] / 2**20:.1f} MiB, peak {mem['VmHWM'] / 2**20:.1f} MiB "
          f"= {mem['VmHWM'] / decoded:.2f} x the decoded image")
    print(f"baseline (a 600 x 400 photo, the same requests) RSS {base['VmRSS'] / 2**20:.1f} "
          f"MiB, peak {base['VmHWM'] / 2**20:.1f} MiB; server peak above the baseline's "
          f"{(mem['VmHWM'] - base['VmHWM']) / decoded:.2f} x the decoded image")


if __name__ == "__main__":
    main()
