"""The pick page's JSON API, over HTTP against a real server on 127.0.0.1 (port 0).

The fit report must be ``rectify solve --json``'s, the preview ``rectify warp``'s pixels,
tiles the image's own pixels in the displayed frame; tokens, paths and bodies are checked.
"""

import http.client
import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from rectify import points as points_io
from rectify.cli.app import app
from rectify.pick import MAX_BODY, PickServer, PickSession

SAMPLES = Path(__file__).resolve().parent.parent / "samples"


class Client:
    def __init__(self, server: PickServer):
        self.port, self.token = server.port, server.token

    def request(self, method, path, body=None, *, token=True, raw=None, headers=None):
        conn = http.client.HTTPConnection("127.0.0.1", self.port, timeout=30)
        head = dict(headers or {})
        if token is True:
            head["X-Rectify-Token"] = self.token
        elif token:
            head["X-Rectify-Token"] = token
        data = raw if raw is not None else (None if body is None else json.dumps(body).encode())
        try:
            conn.request(method, path, body=data, headers=head)
            resp = conn.getresponse()
            content = resp.read()
        finally:
            conn.close()
        return resp.status, resp.getheader("Content-Type", ""), content

    def json(self, method, path, body=None, **kw):
        status, kind, content = self.request(method, path, body, **kw)
        assert kind.startswith("application/json"), (status, kind, content[:200])
        return status, json.loads(content)


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    root = tmp_path_factory.mktemp("pick")
    for name in ("facade.jpg", "facade.csv"):
        shutil.copy(SAMPLES / name, root / name)
    return root


@pytest.fixture(scope="module")
def served(folder):
    server = PickServer(PickSession(folder / "facade.jpg", folder / "facade.csv", root=folder))
    server.start()
    yield server, Client(server)
    server.shutdown()
    server.server_close()


@pytest.fixture()
def client(served):
    return served[1]


def csv_points(folder) -> list[dict]:
    pts = points_io.read(folder / "facade.csv")
    return [{"name": n, "image": ij.tolist(), "object": xy.tolist(), "enabled": bool(e)}
            for n, ij, xy, e in zip(pts.names, pts.image, pts.object, pts.enabled)]


def solve_json(path: Path, cwd: Path) -> dict:
    from typer.testing import CliRunner

    old = os.getcwd()
    os.chdir(cwd)
    try:
        result = CliRunner().invoke(app, ["solve", "--json", str(path)])
    finally:
        os.chdir(old)
    assert result.exit_code == 0, result.output
    return json.loads(result.stdout)


def keeps_serving(client):
    status, state = client.json("GET", "/api/state")
    assert status == 200 and state["image"]["width"] == 1600


# ---------------------------------------------------------------------- token, binding


def test_every_request_needs_the_token(served):
    server, client = served
    assert server.server_address[0] == "127.0.0.1"
    for path in ("/", "/api/state", "/static/pick.js", "/api/overview",
                 "/api/tile?level=0&col=0&row=0", "/api/preview?width=64"):
        assert client.request("GET", path, token=False)[0] == 403, path
        assert client.request("GET", path, token="wrong")[0] == 403, path
    assert client.request("PUT", "/api/points", {"points": []}, token=False)[0] == 403
    assert client.request("POST", "/api/save", {"path": "x.csv"}, token=False)[0] == 403
    assert client.request("GET", f"/api/state?token={server.token}", token=False)[0] == 200
    status, kind, page = client.request("GET", f"/?token={server.token}", token=False)
    assert status == 200 and kind.startswith("text/html")
    assert f"static/pick.js?token={server.token}".encode() in page
    assert client.request("GET", "/api/nothing")[0] == 404
    assert client.request("POST", "/api/state", {})[0] == 405


def test_state_is_the_image_and_its_points(client, folder):
    status, state = client.json("GET", "/api/state")
    assert status == 200
    assert (state["image"]["width"], state["image"]["height"]) == (1600, 1200)
    # 1600 px across: an overview reduced 2 times, tiles at scales 1 to 8
    assert state["image"]["overview"] == {"width": 800, "height": 600, "scale": 2,
                                          "origin": [0.0, 0.0]}
    assert state["folder"] == str(folder.resolve()) and state["output"] == "facade.csv"
    assert state["points"] == csv_points(folder)  # as loaded at the start
    assert state["report"]["rms"] == pytest.approx(0.3295, abs=1e-4)


# ---------------------------------------------------------------------- the fit


def test_put_points_answers_the_solve_report(client, folder):
    status, report = client.json("PUT", "/api/points", {"points": csv_points(folder)})
    assert status == 200
    expected = solve_json(Path("facade.csv"), folder)
    assert report.pop("points_file") == "facade.csv"
    expected.pop("points_file")
    assert report == expected
    status, state = client.json("GET", "/api/state")
    assert state["points"] == csv_points(folder)
    assert state["report"]["rms"] == expected["rms"]


def test_a_point_without_object_coordinates_is_kept_out_of_the_fit(client, folder):
    points = csv_points(folder) + [{"name": "new", "image": [10.0, 20.0], "object": None}]
    status, report = client.json("PUT", "/api/points", {"points": points})
    assert status == 200
    assert [p["name"] for p in report["points"]] == [p["name"] for p in points[:-1]]
    _, state = client.json("GET", "/api/state")
    assert state["points"][-1] == {"name": "new", "image": [10.0, 20.0], "object": None,
                                   "enabled": True}
    status, doc = client.json("POST", "/api/save", {"path": "pending.csv"})
    assert status == 400 and "new" in doc["error"] and "object coordinates" in doc["error"]
    assert not (folder / "pending.csv").exists()


def test_too_few_points_are_kept_and_answered_422(client, folder):
    status, doc = client.json("PUT", "/api/points", {"points": csv_points(folder)[:3]})
    assert status == 422 and "needs at least 4" in doc["error"]
    _, state = client.json("GET", "/api/state")
    assert len(state["points"]) == 3 and "error" in state["report"]
    status, doc = client.json("GET", "/api/preview?width=64")
    assert status == 422
    assert client.json("PUT", "/api/points", {"points": []})[0] == 422


# ---------------------------------------------------------------------- bodies


@pytest.mark.parametrize("raw, message", [
    (b'{"points": [', "invalid JSON"),
    (b"\xff\xfe", "UTF-8"),
    (b'{"points": "all"}', "a list, got a string"),
    (b'[1, 2]', "a list, got a list"),
    (b'{"points": [{"name": "A", "image": "here", "object": [1, 2]}]}', "'image'"),
    (b'{"points": [{"name": "A", "image": [1, 2], "object": [1, "2"]}]}', "'object'"),
    (b'{"points": [{"name": "A", "image": [1, 2], "object": [1, 2], "enabled": 1}]}',
     "'enabled'"),
    (b'{"points": [{"name": "A", "image": [1, 2], "object": [1, 2]}, '
     b'{"name": "A", "image": [3, 4], "object": [5, 6]}]}', "duplicate name"),
    (b'{"points": [{"name": "A", "image": [1, 2], "object": [1, 2]}, '
     b'{"name": "B", "image": [3, 4], "object": [5, 6, 7]}]}', "points[1]"),
    (b'{"points": [{"image": [NaN, 2], "object": [1, 2]}]}', "'image'"),
])
def test_malformed_bodies_are_400s_and_the_server_keeps_serving(client, raw, message):
    status, doc = client.json("PUT", "/api/points", raw=raw)
    assert status == 400 and message in doc["error"], doc
    keeps_serving(client)


def test_a_10_mb_body_is_a_400(client):
    raw = b'{"points": [' + b" " * (10 << 20) + b"]}"
    status, doc = client.json("PUT", "/api/points", raw=raw)
    assert status == 400 and f"{MAX_BODY:,}" in doc["error"]
    keeps_serving(client)


def test_a_body_without_length_and_bad_save_bodies_are_400s(client, served):
    server = served[0]
    conn = http.client.HTTPConnection("127.0.0.1", server.port, timeout=30)
    conn.putrequest("PUT", "/api/points")
    conn.putheader("X-Rectify-Token", server.token)
    conn.endheaders()
    resp = conn.getresponse()
    assert resp.status == 400 and b"Content-Length" in resp.read()
    conn.close()
    for body in ({"path": 3}, {"path": "a.csv", "overwrite": "yes"}, {"where": "a.csv"}, [1]):
        assert client.json("POST", "/api/save", body)[0] == 400, body
    for query in ("width=abc", "width=2", "width=99999"):
        assert client.json("GET", f"/api/preview?{query}")[0] == 400, query
    keeps_serving(client)


# ---------------------------------------------------------------------- folder


@pytest.fixture(scope="module")
def outside(tmp_path_factory, folder):
    other = tmp_path_factory.mktemp("outside")
    shutil.copy(folder / "facade.csv", other / "secret.csv")
    (folder / "link_out").symlink_to(other, target_is_directory=True)
    (folder / "link_file.csv").symlink_to(other / "secret.csv")
    return other


@pytest.mark.parametrize("name", ["../x.csv", "sub/../../x.csv", "..\\x.csv", "{outside}/x.csv",
                                  "link_out/x.csv", "link_file.csv", "/etc/x.csv", "a\0.csv"])
def test_saving_outside_the_folder_is_refused(client, outside, name):
    client.json("PUT", "/api/points", {"points": _points_of(outside)})
    status, doc = client.json("POST", "/api/save", {"path": name.format(outside=outside),
                                                    "overwrite": True})
    assert status == 403, doc
    assert not (outside / "x.csv").exists()
    assert (outside / "secret.csv").read_text().startswith("name,col,row")


def _points_of(outside):
    pts = points_io.read(outside / "secret.csv")
    return [{"name": n, "image": ij.tolist(), "object": xy.tolist()}
            for n, ij, xy in zip(pts.names, pts.image, pts.object)]


@pytest.mark.parametrize("name", ["../outside/secret.csv", "{outside}/secret.csv",
                                  "link_out/secret.csv", "link_file.csv"])
def test_loading_outside_the_folder_is_refused(client, outside, name):
    status, doc = client.json("POST", "/api/load", {"path": name.format(outside=outside)})
    assert status == 403, doc
    status, doc = client.json("POST", "/api/survey", {"path": name.format(outside=outside)})
    assert status == 403, doc


def test_save_writes_each_format_and_asks_before_replacing(client, folder):
    client.json("PUT", "/api/points", {"points": csv_points(folder)})
    expected = points_io.read(folder / "facade.csv")
    for name in ("saved.points", "saved.json", str(folder / "sub_saved.csv")):
        status, doc = client.json("POST", "/api/save", {"path": name})
        assert status == 200, doc
        back = points_io.read(folder / Path(name).name)
        np.testing.assert_array_equal(back.image, expected.image)
        np.testing.assert_array_equal(back.object, expected.object)
        if not name.endswith(".points"):  # .points files hold no names
            assert back.names == expected.names
    before = (folder / "facade.csv").read_bytes()
    status, doc = client.json("POST", "/api/save", {"path": "facade.csv"})
    assert status == 409 and doc["exists"] is True
    assert (folder / "facade.csv").read_bytes() == before
    assert client.json("POST", "/api/save", {"path": "facade.csv", "overwrite": True})[0] == 200
    replaced = points_io.read(folder / "facade.csv")
    assert replaced.names == expected.names
    np.testing.assert_array_equal(replaced.image, expected.image)
    # a file this session wrote is replaced without asking again, with the points as now
    moved = csv_points(folder)
    moved[0]["image"] = [moved[0]["image"][0] + 1.5, moved[0]["image"][1]]
    client.json("PUT", "/api/points", {"points": moved})
    assert client.json("POST", "/api/save", {"path": "saved.points"})[0] == 200
    again = points_io.read(folder / "saved.points")
    np.testing.assert_allclose(again.image[0], expected.image[0] + [1.5, 0], atol=1e-6)
    client.json("PUT", "/api/points", {"points": csv_points(folder)})


def test_load_and_survey_inside_the_folder(client, folder):
    status, state = client.json("POST", "/api/load", {"path": "saved.points"})
    assert status == 200 and [p["name"] for p in state["points"]][:2] == ["P1", "P2"]
    (folder / "survey.csv").write_text("# surveyed\nName;X;Y\nD-BL;5,3;0,15\nG1-BL;1,2;1,0\n")
    status, doc = client.json("POST", "/api/survey", {"path": "survey.csv"})
    assert status == 200 and doc == {"coordinates": {"D-BL": [5.3, 0.15], "G1-BL": [1.2, 1.0]}}
    status, doc = client.json("POST", "/api/survey", {"text": "name,x,y,z\nA,1,2,3\n"})
    assert doc == {"coordinates": {"A": [1.0, 2.0, 3.0]}}
    status, doc = client.json("POST", "/api/survey", {"text": "name,x\nA,1\n"})
    assert status == 400 and "y" in doc["error"]
    assert client.json("POST", "/api/load", {"path": "nothing.csv"})[0] == 400


# ---------------------------------------------------------------------- pixels


def _decoded(content: bytes) -> np.ndarray:
    return cv2.imdecode(np.frombuffer(content, np.uint8), cv2.IMREAD_UNCHANGED)


def test_preview_is_the_warp_of_rectify_warp(client, folder, tmp_path):
    from rectify.jobs import rectify_file

    client.json("PUT", "/api/points", {"points": csv_points(folder)})
    status, kind, content = client.request("GET", "/api/preview?width=240")
    assert status == 200 and kind == "image/png"
    preview = _decoded(content)
    rectify_file(folder / "facade.jpg", folder / "facade.csv", tmp_path / "warp.png",
                 size=(240, None))
    warped = cv2.imread(str(tmp_path / "warp.png"), cv2.IMREAD_UNCHANGED)
    assert preview.shape == warped.shape and preview.shape[1] == 240
    assert np.abs(preview.astype(int) - warped.astype(int)).max() <= 1


def test_preview_of_a_large_image_reduces_the_image_it_holds(folder, tmp_path, monkeypatch):
    """A large image's preview is reduced from the pixels the server holds, not decoded
    again: for a PNG, whose reduced decode is that same area average, exactly warp's."""
    from rectify.jobs import rectify_file

    png = tmp_path / "facade.png"
    cv2.imwrite(str(png), cv2.imread(str(folder / "facade.jpg")))
    session = PickSession(png, root=tmp_path)
    session.tiles.separate = True  # as for 8 MP and more
    session.set_points({"points": csv_points(folder)})
    assert session.tiles.overview.scale == 2  # kept: a reduction by 2 is the overview
    import rectify.jobs

    for width in (240, 120):  # the warp reduces these by 2 and by 4
        with monkeypatch.context() as m:  # no decode: the image the server holds
            m.setattr(rectify.jobs, "read_image", None)
            preview = _decoded(session.preview(width))
        out = tmp_path / f"warp{width}.png"
        rectify_file(png, folder / "facade.csv", out, size=(width, None))
        warped = cv2.imread(str(out), cv2.IMREAD_UNCHANGED)
        assert preview.shape == warped.shape
        assert np.abs(preview.astype(int) - warped.astype(int)).max() <= 1, width
    assert list(session._reduced) == [2]  # nothing decoded or kept besides these two


def test_tiles_are_the_image_pixels(client):
    full = cv2.imread(str(SAMPLES / "facade.jpg"))
    status, kind, content = client.request("GET", "/api/overview")
    assert status == 200 and _decoded(content).shape == (600, 800, 3)
    # level 0, tile (1, 2): full pixels cols 256..511, rows 512..767; JPEG within a few levels
    tile = _decoded(client.request("GET", "/api/tile?level=0&col=1&row=2")[2]).astype(float)
    assert tile.shape == (256, 256, 3)
    assert np.abs(tile - full[512:768, 256:512]).mean() < 3
    # the last column and row are smaller: 1600 = 6·256 + 64, 1200 = 4·256 + 176
    assert _decoded(client.request("GET", "/api/tile?level=0&col=6&row=4")[2]).shape == (
        176, 64, 3)
    # level 1 pixel k is the mean of full pixels 2k, 2k+1 (not shifted by half a pixel)
    tile = _decoded(client.request("GET", "/api/tile?level=1&col=0&row=1")[2]).astype(float)
    mean = full[512:1024, 0:512].reshape(256, 2, 256, 2, 3).mean(axis=(1, 3))
    assert np.abs(tile - mean).mean() < 3
    shifted = full[513:1025, 1:513].reshape(256, 2, 256, 2, 3).mean(axis=(1, 3))
    assert np.abs(tile - mean).mean() < np.abs(tile - shifted).mean()
    for query in ("level=0&col=7&row=0", "level=4&col=0&row=0", "level=0&col=-1&row=0",
                  "level=0&col=x&row=0", "level=0&row=0"):
        assert client.request("GET", f"/api/tile?{query}")[0] == 400, query


def test_an_exif_rotated_photo_is_shown_as_a_viewer_shows_it(tmp_path):
    from PIL import Image as PILImage

    stored = np.zeros((40, 60, 3), np.uint8)
    stored[5, 50] = (255, 255, 255)
    exif = PILImage.Exif()
    exif[0x0112] = 6  # rotate 90° clockwise to display
    PILImage.fromarray(stored).save(tmp_path / "rot.jpg", exif=exif.tobytes(), quality=100)
    session = PickSession(tmp_path / "rot.jpg", root=tmp_path)
    assert session.size == (40, 60)  # displayed: 40 wide, 60 high
    shown = cv2.imdecode(np.frombuffer(session.tiles.tile(0, 0, 0), np.uint8),
                         cv2.IMREAD_GRAYSCALE)
    # stored (col 50, row 5) is displayed at col = 40 - 1 - 5 = 34, row = 50
    assert np.unravel_index(np.argmax(shown), shown.shape) == (50, 34)
    rows = [{"name": f"P{i}", "image": ij, "object": xy} for i, (ij, xy) in enumerate(
        [([2, 3], [0, 0]), ([35, 4], [1, 0]), ([36, 55], [1, 1]), ([3, 50], [0, 1])])]
    session.set_points({"points": rows})
    with pytest.raises(Exception, match="EXIF orientation 6"):
        session.save("rot.points")
    session.save("rot.csv")
    assert points_io.read(tmp_path / "rot.csv").image[1].tolist() == [35.0, 4.0]


# ---------------------------------------------------------------------- the command


def test_the_command_prints_its_address_and_stops_on_ctrl_c(folder):
    proc = subprocess.Popen(
        [sys.executable, "-m", "rectify", "pick", "facade.jpg", "facade.csv", "-o", "out.json",
         "--no-browser"], cwd=folder, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        text=True)
    try:
        line = proc.stdout.readline()
        found = re.fullmatch(r"open http://127\.0\.0\.1:(\d+)/\?token=([\w-]+)\n", line)
        assert found, line
        conn = http.client.HTTPConnection("127.0.0.1", int(found[1]), timeout=30)
        conn.request("GET", f"/api/state?token={found[2]}")
        resp = conn.getresponse()
        state = json.loads(resp.read())
        conn.close()
        assert resp.status == 200 and state["output"] == "out.json"
        assert len(state["points"]) == 8
    finally:
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err
    assert "stopped" in err and "Traceback" not in err


def test_the_command_stops_whole_while_a_large_image_decodes(tmp_path):
    """Stopped at once, by Ctrl-C, SIGTERM or a port in use, while the 8 MP image is being
    decoded in a child process: the exit code and one line of every command, and nothing
    left in /dev/shm (a thread torn down inside OpenCV would abort the process instead)."""
    small = np.random.default_rng(3).integers(0, 256, (50, 66, 3), dtype=np.uint8)
    cv2.imwrite(str(tmp_path / "big.jpg"), cv2.resize(small, (3300, 2500)))
    shm = Path("/dev/shm")
    before = set(shm.iterdir()) if shm.is_dir() else set()
    command = [sys.executable, "-m", "rectify", "pick", "big.jpg", "--no-browser"]
    for sig, code, last in ((signal.SIGINT, 0, "stopped"),
                            (signal.SIGTERM, 143, "error: terminated (SIGTERM)")):
        proc = subprocess.Popen(command, cwd=tmp_path, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)
        assert proc.stdout.readline().startswith("open http://127.0.0.1:")
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=60)
        assert (proc.returncode, err.strip().splitlines()[-1]) == (code, last), err
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        done = subprocess.run([*command, "--port", str(taken.getsockname()[1])], cwd=tmp_path,
                              capture_output=True, text=True, timeout=60)
    assert done.returncode == 1 and done.stderr.count("\n") == 1, done.stderr
    assert "Address already in use" in done.stderr
    assert (set(shm.iterdir()) if shm.is_dir() else set()) <= before


def test_a_file_replaced_since_the_session_saved_it_is_asked_for_again(tmp_path, folder):
    from rectify.pick.session import Exists

    shutil.copy(folder / "facade.jpg", tmp_path)
    session = PickSession(tmp_path / "facade.jpg", folder / "facade.csv", root=tmp_path)
    session.save("mine.csv")
    session.save("mine.csv")  # its own file, unchanged: replaced without asking
    (tmp_path / "other.csv").write_text("the user's own\n")
    os.replace(tmp_path / "other.csv", tmp_path / "mine.csv")
    with pytest.raises(Exists, match="mine.csv: exists already"):
        session.save("mine.csv")
    assert (tmp_path / "mine.csv").read_text() == "the user's own\n"
    session.save("mine.csv", overwrite=True)
    assert points_io.read(tmp_path / "mine.csv").n == 8


@pytest.mark.parametrize("target", ["outside", "inside"])
def test_points_read_through_a_link_are_saved_beside_the_image(tmp_path, folder, target):
    root = tmp_path / "work"
    root.mkdir()
    shutil.copy(folder / "facade.jpg", root)
    real = (tmp_path if target == "outside" else root) / "real.csv"
    shutil.copy(folder / "facade.csv", real)
    (root / "link.csv").symlink_to(real)
    session = PickSession(root / "facade.jpg", root / "link.csv", root=root)
    assert session.output == root / "facade.csv" and len(session.state()["points"]) == 8


def test_the_command_refuses_an_output_outside_the_folder(folder, runner):
    old = os.getcwd()
    os.chdir(folder)
    try:
        result = runner.invoke(app, ["pick", "facade.jpg", "-o", "../out.csv", "--no-browser"])
    finally:
        os.chdir(old)
    assert result.exit_code == 1
    assert result.stderr.startswith("error: ../out.csv: '..' is not allowed")


def test_a_large_image_is_decoded_apart_into_the_same_pixels(tmp_path):
    from rectify.pick.tiles import TileSource

    before = set(os.listdir("/dev/shm")) if os.path.isdir("/dev/shm") else set()
    here = TileSource(SAMPLES / "facade.jpg", (1600, 1200))
    apart = TileSource(SAMPLES / "facade.jpg", (1600, 1200), separate_decode=0)
    assert apart.separate and not here.separate
    full = apart.full(timeout=60).pixels
    assert not full.flags.writeable
    np.testing.assert_array_equal(full, here.full(timeout=60).pixels)
    assert apart.tile(0, 3, 2) == here.tile(0, 3, 2)
    if os.path.isdir("/dev/shm"):  # the hand-over file is gone once mapped
        assert not {n for n in set(os.listdir("/dev/shm")) - before
                    if n.startswith("rectify-pick-")}


def test_points_outside_the_folder_save_by_their_name_inside(tmp_path):
    session = PickSession(SAMPLES / "facade.jpg", SAMPLES / "facade.csv", root=tmp_path)
    assert session.output == tmp_path.resolve() / "facade.csv"
    assert session.state()["output"] == "facade.csv" and len(session.state()["points"]) == 8
    with pytest.raises(Exception, match="outside the folder"):
        PickSession(SAMPLES / "facade.jpg", output=SAMPLES / "x.csv", root=tmp_path)


def test_a_port_in_use_is_one_error(served, folder, runner):
    old = os.getcwd()
    os.chdir(folder)
    try:
        result = runner.invoke(app, ["pick", "facade.jpg", "--port", str(served[0].port),
                                     "--no-browser"])
    finally:
        os.chdir(old)
    assert result.exit_code == 1
    assert result.stderr.startswith(f"error: cannot serve on 127.0.0.1:{served[0].port}: ")


def test_3d_points_answer_the_11_parameter_report_and_no_preview(tmp_path):
    shutil.copy(SAMPLES / "ortho_building.csv", tmp_path / "building.csv")
    server = PickServer(PickSession(SAMPLES / "ortho_building.jpg", root=tmp_path))
    server.start()
    try:
        client = Client(server)
        pts = points_io.read(tmp_path / "building.csv")
        body = {"points": [{"name": n, "image": ij.tolist(), "object": xyz.tolist()}
                           for n, ij, xyz in zip(pts.names, pts.image, pts.object)]}
        status, report = client.json("PUT", "/api/points", body)
        assert status == 200 and report["model"] == "11-parameter"
        expected = solve_json(Path("building.csv"), tmp_path)
        assert report.pop("points_file") == "ortho_building.csv"  # the default save path
        expected.pop("points_file")
        assert report == expected and "focal_px" in report["camera"]  # the camera recovered
        status, doc = client.json("GET", "/api/preview?width=64")
        assert status == 422 and "2D object points" in doc["error"]
    finally:
        server.shutdown()
        server.server_close()


def test_if_the_decoding_child_fails_the_image_is_decoded_here(monkeypatch):
    from rectify.pick import tiles

    def fails(*args):
        raise OSError("no room")

    monkeypatch.setattr(tiles, "_decode_apart", fails)
    source = tiles.TileSource(SAMPLES / "facade.jpg", (1600, 1200), separate_decode=0)
    full = source.full(timeout=60).pixels
    assert full.flags.writeable and full.shape == (1200, 1600, 3)


def test_the_page_is_not_framed_and_runs_only_its_own_script(served):
    conn = http.client.HTTPConnection("127.0.0.1", served[0].port, timeout=30)
    conn.request("GET", "/", headers={"X-Rectify-Token": served[0].token})
    resp = conn.getresponse()
    resp.read()
    conn.close()
    assert "frame-ancestors 'none'" in resp.getheader("Content-Security-Policy")
    assert resp.getheader("X-Frame-Options") == "DENY"


@pytest.mark.parametrize("dtype, channels", [(np.uint16, 3), (np.float32, 1), (np.uint8, 4)])
def test_tiles_of_other_pixel_types_are_8_bit(dtype, channels):
    from rectify.pick.tiles import display_bytes

    top = {np.uint16: 65535, np.float32: 1.0, np.uint8: 255}[dtype]
    ramp = (np.linspace(0, 1, 64)[None, :] * top).astype(dtype).repeat(8, axis=0)
    pixels = ramp if channels == 1 else np.dstack([ramp] * channels)
    data = display_bytes(pixels)
    shown = _decoded(data)
    shown = shown if shown.ndim == 2 else shown[..., 0]
    assert data.startswith(b"\x89PNG") == (channels == 4)  # alpha: PNG, else JPEG
    assert shown.dtype == np.uint8 and abs(int(shown.max()) - 255) <= 2
    assert int(shown.min()) <= 2
