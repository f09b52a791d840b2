"""The demo page at / (service/static, served by service.demo) end to end.

Headless Chromium (Debian `chromium` + `chromedriver`, driven by Selenium) against a real
`python -m service` process on 127.0.0.1, serving tiny models exported to a temporary
folder and the committed MediaPipe front end (models/mediapipe): a synthetic photo goes in
with a drawn hand box, and one hand's card, the overlay, the UV texture, the WebGL mesh, the
timings and the GLB download must come out. Without a box the page asks for every hand
(hands=all) and shows a card per hand the service found, or, when it found none, the
message that says to draw a box; the side select and a drawn box are sent as the API's
`side`, `bbox` and `hands=one`. A text file, an inconsistent samples file, a dropped network
and a missing API key must each show their message, verbatim; the key entered in the page
must then be sent. The page's JS conventions (UV texels, per-corner geometry, the
camera-frame flip) are checked against handtex in the browser.

`make test` installs the browser first (scripts/install_browser.sh); without it these tests
skip and say so. Two environment variables serve the README, not the test:
HANDTEX_DEMO_MODEL_DIR serves that model folder instead of the tiny export, and
HANDTEX_DEMO_SCREENSHOT writes the page's screenshot there too (docs/demo_page.png).
"""

from __future__ import annotations

import base64
import contextlib
import io
import json
import os
import re
import shutil
import socket
import subprocess
import sys
import tempfile
import time
import urllib.error
import urllib.request
import uuid
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

ROOT = Path(__file__).resolve().parents[1]
STATIC = ROOT / "service" / "static"
DATA = ROOT / "tests" / "data"
BOX_PHOTO = DATA / "hand.jpg"  # with its box in hand.json: the one-hand path
# A photo in which the palm detector finds hands without a box (hand.jpg: one, as the
# serve smoke check also relies on); a photo with several hands also runs the selection part.
DETECT_PHOTO = DATA / "hand.jpg"
NO_HAND_MESSAGE = "No hand found — draw a box around the hand and try again."
CHROMIUM = Path("/usr/bin/chromium")
CHROMEDRIVER = Path("/usr/bin/chromedriver")
THREE_VERSION = "0.185.0"
TINY_COMPLETER = dict(embed_exp=4, layers=2, heads=2, decoder_channels=[16, 16, 8, 8, 4])
VIEWER_BACKGROUND = (0x23, 0x27, 0x2E)  # viewer.js BACKGROUND
CHROME_ARGS = [
    "--headless=new",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--use-angle=swiftshader",  # WebGL without a GPU
    "--enable-unsafe-swiftshader",
    "--window-size=1400,1400",
]
WAIT_S = 30


# --- the page's files (no browser needed) -------------------------------------------------


def test_page_loads_nothing_from_outside_the_package():
    html = (STATIC / "index.html").read_text()
    refs = re.findall(r'(?:src|href)="([^"]+)"', html)
    refs += json.loads(re.search(r'<script type="importmap">(.*?)</script>', html, re.S)[1])[
        "imports"
    ].values()
    assert refs and not [r for r in refs if "//" in r], "the page must not use a CDN"
    for ref in refs:
        if ref.startswith(("./static/", "static/")) and not ref.endswith("/"):
            assert (STATIC / ref.split("static/", 1)[1]).is_file(), ref
    for js in (STATIC / "js").glob("*.js"):
        assert not re.search(r"""from\s+["']https?:""", js.read_text()), js.name


def test_three_is_vendored_with_its_licence_and_version():
    three = STATIC / "vendor" / "three"
    assert "MIT License" in (three / "LICENSE").read_text()
    assert f"three {THREE_VERSION}" in (STATIC / "vendor" / "VERSIONS").read_text()
    assert THREE_VERSION in (three / "README.md").read_text()
    orbit = three / "examples" / "jsm" / "controls" / "OrbitControls.js"
    assert "from 'three'" in orbit.read_text()  # resolved by the page's import map


# --- a real service -------------------------------------------------------------------------


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _http(url: str, data: bytes | None = None, headers: dict | None = None):
    """(status, headers, body) of a request; 4xx/5xx are returned, not raised."""
    req = urllib.request.Request(url, data=data, headers=headers or {})
    try:
        with urllib.request.urlopen(req, timeout=30) as r:
            return r.status, r.headers, r.read()
    except urllib.error.HTTPError as e:
        return e.code, e.headers, e.read()


def _multipart(fields: dict[str, str], files: dict[str, tuple[str, bytes, str]]):
    boundary = uuid.uuid4().hex
    parts = []
    for name, value in fields.items():
        parts.append(f'--{boundary}\r\nContent-Disposition: form-data; name="{name}"\r\n\r\n')
        parts.append(f"{value}\r\n")
    for name, (filename, content, ctype) in files.items():
        parts.append(
            f'--{boundary}\r\nContent-Disposition: form-data; name="{name}"; '
            f'filename="{filename}"\r\nContent-Type: {ctype}\r\n\r\n'
        )
        parts.append(content)
        parts.append("\r\n")
    parts.append(f"--{boundary}--\r\n")
    body = b"".join(p.encode() if isinstance(p, str) else p for p in parts)
    return body, {"Content-Type": f"multipart/form-data; boundary={boundary}"}


@pytest.fixture(scope="module")
def model_dir(tmp_path_factory) -> Path:
    """Tiny untrained regressor and completer, exported as the service expects them."""
    if os.environ.get("HANDTEX_DEMO_MODEL_DIR"):
        return Path(os.environ["HANDTEX_DEMO_MODEL_DIR"])
    import torch

    from export.onnx_export import (
        COMPLETER_FILE,
        REGRESSOR_FILE,
        export_completer,
        export_regressor,
    )
    from training.models import Regressor
    from training.texture.completer import CompleterConfig, TextureCompleter

    out = tmp_path_factory.mktemp("models")
    torch.manual_seed(0)
    export_regressor(Regressor("tiny").eval(), out / REGRESSOR_FILE)
    export_completer(
        TextureCompleter(CompleterConfig(**TINY_COMPLETER)).eval(), out / COMPLETER_FILE
    )
    return out


@contextlib.contextmanager
def _serve(model_dir: Path, log: Path, api_key: str | None = None):
    """`python -m service` on a free port of 127.0.0.1; yields its URL once /readyz is 200."""
    port = _free_port()
    env = {
        **os.environ,
        "HANDTEX_HOST": "127.0.0.1",
        "HANDTEX_PORT": str(port),
        "HANDTEX_MODEL_DIR": str(model_dir),
        "HANDTEX_THREADS": "1",
    }
    env.pop("HANDTEX_API_KEY", None)
    if api_key:
        env["HANDTEX_API_KEY"] = api_key
    with open(log, "wb") as out:
        proc = subprocess.Popen(
            [sys.executable, "-m", "service"],
            cwd=ROOT,
            env=env,
            stdout=out,
            stderr=subprocess.STDOUT,
        )
    url = f"http://127.0.0.1:{port}/"
    try:
        deadline = time.monotonic() + 60
        while True:
            if proc.poll() is not None:
                pytest.fail(f"python -m service exited with {proc.returncode}:\n{log.read_text()}")
            try:
                if _http(url + "readyz")[0] == 200:
                    break
            except OSError:
                pass
            if time.monotonic() > deadline:
                pytest.fail(f"the service never became ready:\n{log.read_text()}")
            time.sleep(0.2)
        yield url
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


@pytest.fixture(scope="module")
def service_url(model_dir, tmp_path_factory):
    with _serve(model_dir, tmp_path_factory.mktemp("service") / "service.log") as url:
        yield url


def test_router_serves_the_page_and_nothing_outside_static(service_url):
    status, headers, body = _http(service_url)
    assert status == 200 and headers["Content-Type"].startswith("text/html")
    assert b'<script type="importmap">' in body
    status, headers, _ = _http(service_url + "static/js/main.js")
    assert status == 200 and "javascript" in headers["Content-Type"]
    status, headers, _ = _http(service_url + "static/vendor/three/build/three.module.min.js")
    assert status == 200 and "javascript" in headers["Content-Type"]
    for escape in ("static/%2e%2e/demo.py", "static/..%2fdemo.py", "static/nothing.js"):
        assert _http(service_url + escape)[0] == 404, escape


# --- the browser ----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def downloads(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("downloads")


@pytest.fixture(scope="module")
def browser(downloads):
    if not (CHROMIUM.exists() and CHROMEDRIVER.exists()):
        pytest.skip(
            f"no {CHROMIUM} / {CHROMEDRIVER}: run scripts/install_browser.sh as root "
            "(make test does) to run the demo page's browser tests"
        )
    os.environ.setdefault("SE_OFFLINE", "true")  # selenium-manager must not go online
    from selenium import webdriver  # the dev extra: missing is a failure, not a skip
    from selenium.webdriver.chrome.service import Service

    profile = tempfile.mkdtemp(prefix="handtex-chromium-")
    options = webdriver.ChromeOptions()
    options.binary_location = str(CHROMIUM)
    for arg in [*CHROME_ARGS, f"--user-data-dir={profile}"]:
        options.add_argument(arg)
    options.add_experimental_option(
        "prefs",
        {"download.default_directory": str(downloads), "download.prompt_for_download": False},
    )
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    driver = webdriver.Chrome(service=Service(str(CHROMEDRIVER)), options=options)
    driver.execute_cdp_cmd(
        "Browser.setDownloadBehavior", {"behavior": "allow", "downloadPath": str(downloads)}
    )
    try:
        yield driver
    finally:
        driver.quit()
        shutil.rmtree(profile, ignore_errors=True)


def _wait(driver, condition, what: str, timeout: float = WAIT_S):
    from selenium.common.exceptions import TimeoutException
    from selenium.webdriver.support.ui import WebDriverWait

    try:
        return WebDriverWait(driver, timeout).until(condition)
    except TimeoutException:
        errors = [e["message"] for e in driver.get_log("browser") if e["level"] == "SEVERE"]
        pytest.fail(f"timed out waiting for {what}; browser errors: {errors}")


def _by_id(driver, element_id: str):
    from selenium.webdriver.common.by import By

    return driver.find_element(By.ID, element_id)


def _open(driver, url: str) -> None:
    driver.get(url)
    _wait(driver, lambda d: d.execute_script("return document.body.dataset.ready"), "the modules")


@contextlib.contextmanager
def _fresh_tab(driver, url: str):
    """The page in a new tab, closed afterwards: the reconstructed page keeps its state."""
    home = driver.current_window_handle
    driver.switch_to.new_window("tab")
    try:
        _open(driver, url)
        yield
    finally:
        driver.close()
        driver.switch_to.window(home)


def _state(driver, panel: str) -> str | None:
    return _by_id(driver, panel).get_attribute("data-state")


def _finished(panel: str):
    return lambda d: _state(d, panel) in ("done", "error")


def _js_errors(driver) -> list[str]:
    """SEVERE console entries, less the failed requests the error tests make on purpose."""
    entries = [e["message"] for e in driver.get_log("browser") if e["level"] == "SEVERE"]
    return [m for m in entries if "Failed to load resource" not in m]


def _drag(driver, element, start_px, end_px, size_px) -> None:
    """Drag on `element` between two points given in its own pixel grid of `size_px`."""
    from selenium.webdriver.common.action_chains import ActionChains

    rect = element.rect
    sx, sy = rect["width"] / size_px[0], rect["height"] / size_px[1]

    def offset(p):  # from the element's centre, in CSS pixels
        return p[0] * sx - rect["width"] / 2, p[1] * sy - rect["height"] / 2

    (x0, y0), (x1, y1) = offset(start_px), offset(end_px)
    chain = ActionChains(driver).move_to_element_with_offset(element, x0, y0).click_and_hold()
    for t in (0.33, 0.66, 1.0):  # several moves, like a hand
        chain.move_to_element_with_offset(element, x0 + t * (x1 - x0), y0 + t * (y1 - y0))
    chain.release().perform()


def _canvas_pixels(driver, canvas_id: str) -> np.ndarray:
    url = driver.execute_script(f"return document.getElementById('{canvas_id}').toDataURL()")
    return np.asarray(Image.open(io.BytesIO(base64.b64decode(url.split(",", 1)[1]))).convert("RGB"))


def _changed_share(a: np.ndarray, b: np.ndarray, levels: int = 8) -> float:
    """Share of the pixels of two canvas images (H, W, 3) that differ by more than `levels`
    in some channel: a moved view changes the hand's pixels, however small the hand is drawn
    (a mean over the canvas would depend on that size)."""
    return float((np.abs(a.astype(int) - b).max(-1) > levels).mean())


def _record_requests(driver) -> None:
    """Wrap the page's fetch so that every multipart request's text fields are kept."""
    driver.execute_script(
        """
        if (window.__sent) return;
        window.__sent = [];
        const original = window.fetch.bind(window);
        window.fetch = (url, init = {}) => {
          if (init.body instanceof FormData) {
            const fields = {};
            for (const [k, v] of init.body.entries()) if (typeof v === "string") fields[k] = v;
            window.__sent.push(fields);
          }
          return original(url, init);
        };
        """
    )


def _last_sent(driver) -> dict[str, str]:
    sent = driver.execute_script("return window.__sent")
    assert sent, "the page sent no multipart request"
    return sent[-1]


def _cards(driver) -> list:
    return driver.find_elements("css selector", "#hands .hand-card")


def _card_field(card, field: str) -> str:
    return card.find_element("css selector", f'[data-field="{field}"]').text


def _choose_side(driver, side: str) -> None:
    from selenium.webdriver.support.ui import Select

    Select(_by_id(driver, "side")).select_by_value(side)


def _run(driver) -> None:
    _by_id(driver, "run").click()
    _wait(driver, _finished("panel-reconstruct"), "the reconstruction")


@pytest.fixture(scope="module")
def photo(tmp_path_factory):
    """A synthetic photo with one hand, and its hand box."""
    from training.synth.engine import SyntheticHands

    full = SyntheticHands(seed=0).full_image(0)
    path = tmp_path_factory.mktemp("photo") / "synthetic_hand.png"
    Image.fromarray(full.image).save(path)
    return path, full.image.shape[1::-1], [float(x) for x in full.bbox]


@pytest.fixture(scope="module")
def reconstructed(browser, service_url, photo):
    """The page after one reconstruction: the photo, a drawn hand box, side right, Run."""
    path, (width, height), bbox = photo
    _open(browser, service_url)
    _record_requests(browser)
    _by_id(browser, "image-input").send_keys(str(path))
    _wait(browser, lambda d: _by_id(d, "run").is_enabled(), "the Run button")
    _drag(browser, _by_id(browser, "photo-canvas"), bbox[:2], bbox[2:], (width, height))
    _choose_side(browser, "right")
    t0 = time.monotonic()
    _by_id(browser, "run").click()
    _wait(browser, _finished("panel-reconstruct"), "the reconstruction")
    _wait(browser, lambda d: _by_id(d, "mesh-canvas").is_displayed(), "the 3D canvas")
    return {"seconds": time.monotonic() - t0, "bbox": bbox, "sent": _last_sent(browser)}


def test_reconstruct_shows_overlay_texture_mesh_and_timings(browser, reconstructed, tmp_path):
    _by_id(browser, "tab-reconstruct").click()  # the other tests may have left tab 2
    assert _state(browser, "panel-reconstruct") == "done", _by_id(browser, "error").text
    assert not _by_id(browser, "error").is_displayed()

    drawn = [
        float(x) for x in _by_id(browser, "bbox-text").text.split(":")[1].split("(")[0].split(",")
    ]
    assert np.allclose(drawn, reconstructed["bbox"], atol=3), (drawn, reconstructed["bbox"])

    natural = browser.execute_script(
        "const i = document.getElementById('overlay'); return [i.complete, i.naturalWidth];"
    )
    assert natural[0] and natural[1] > 0, "the overlay PNG did not decode"
    texture = browser.execute_script(
        "const i = document.getElementById('texture'); return [i.naturalWidth, i.naturalHeight];"
    )
    assert texture == [224, 224]

    pixels = _canvas_pixels(browser, "mesh-canvas")
    differs = np.abs(pixels.astype(int) - VIEWER_BACKGROUND).sum(-1) > 30
    assert 0.01 < differs.mean() < 0.95, f"mesh covers {differs.mean():.1%} of the canvas"
    assert pixels[differs].std() > 3, "the mesh is drawn in one flat colour"

    stages = [r.text.split() for r in browser.find_elements("css selector", "#timings tbody tr")]
    assert any(r[0] == "total" for r in stages) and all(float(r[-1]) >= 0 for r in stages)

    # A drawn box: that hand alone, asked for with hands=one, shown as a one-hand list.
    sent = reconstructed["sent"]
    assert sent["hands"] == "one" and sent["side"] == "right", sent
    assert np.allclose([float(v) for v in sent["bbox"].split(",")], reconstructed["bbox"], atol=3)
    cards = _cards(browser)
    assert len(cards) == 1 and cards[0].get_attribute("aria-selected") == "true"
    assert _card_field(cards[0], "side") == "right"
    assert _card_field(cards[0], "detection_score").startswith("—")  # no detector: box given
    assert cards[0].find_element("css selector", "img.hand-texture").get_attribute("src")
    assert not _by_id(browser, "no-hands").is_displayed()

    shot = tmp_path / "demo_page.png"
    browser.save_screenshot(str(shot))
    assert Image.open(shot).size[0] > 0
    if os.environ.get("HANDTEX_DEMO_SCREENSHOT"):  # the README's copy, in 256 colours
        Image.open(shot).convert("RGB").quantize(256).save(
            os.environ["HANDTEX_DEMO_SCREENSHOT"], optimize=True
        )
    assert not _js_errors(browser)


def test_viewer_orbits_and_zooms(browser, reconstructed):
    _by_id(browser, "tab-reconstruct").click()  # the other tests may have left tab 2
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.actions.wheel_input import ScrollOrigin

    canvas = _by_id(browser, "mesh-canvas")
    before = _canvas_pixels(browser, "mesh-canvas")
    ActionChains(browser).move_to_element(canvas).click_and_hold().move_by_offset(
        80, 30
    ).release().perform()
    orbited = _canvas_pixels(browser, "mesh-canvas")
    assert _changed_share(orbited, before) > 0.01, "dragging did not orbit"
    ActionChains(browser).scroll_from_origin(ScrollOrigin.from_element(canvas), 0, -300).perform()
    zoomed = _canvas_pixels(browser, "mesh-canvas")
    assert _changed_share(zoomed, orbited) > 0.01, "the wheel did not zoom"
    _by_id(browser, "reset-view").click()


def test_download_glb(browser, reconstructed, downloads, photo):
    _by_id(browser, "tab-reconstruct").click()  # the other tests may have left tab 2
    _by_id(browser, "download-glb").click()
    _wait(browser, lambda d: "Downloaded" in _by_id(d, "status").text, "the GLB download")
    name = f"{photo[0].stem}_right.glb"  # one hand (the drawn box), side right
    _wait(browser, lambda d: (downloads / name).exists(), f"{name} on disk", timeout=10)
    assert (downloads / name).read_bytes()[:4] == b"glTF"


def test_complete_texture_from_brushed_texels(browser, reconstructed):
    _by_id(browser, "tab-complete").click()
    brush = _by_id(browser, "brush-canvas")
    _drag(browser, brush, (40, 60), (150, 120), (224, 224))
    count = int(_by_id(browser, "samples-text").text.split()[0])
    assert count > 100
    _by_id(browser, "complete").click()
    _wait(browser, _finished("panel-complete"), "the completed texture")
    assert _state(browser, "panel-complete") == "done", _by_id(browser, "complete-error").text
    size = browser.execute_script("return document.getElementById('completed').naturalWidth")
    assert size == 224
    assert _by_id(browser, "use-on-mesh").is_enabled()
    _by_id(browser, "use-on-mesh").click()
    _wait(browser, lambda d: "on the mesh" in _by_id(d, "complete-status").text, "the new map")
    assert not _js_errors(browser)


def _set_offline(driver, offline: bool) -> None:
    driver.execute_cdp_cmd("Network.enable", {})
    conditions = {"latency": 0, "downloadThroughput": -1, "uploadThroughput": -1}
    driver.execute_cdp_cmd("Network.emulateNetworkConditions", {"offline": offline, **conditions})


def _api_detail(status_body) -> str:
    status, _, body = status_body
    assert 400 <= status < 500, (status, body[:200])
    return json.loads(body)["detail"]


def _shown_message(driver, box_id: str) -> str:
    return driver.execute_script(
        f"return document.querySelector('#{box_id} .message')?.textContent ?? null"
    )


def test_samples_file_error_is_the_api_message(browser, service_url, reconstructed, tmp_path):
    samples = {"uv": [[0.5, 0.5], [0.25, 0.75]], "rgb": [[10, 20, 30]]}  # lengths differ
    path = tmp_path / "bad_samples.json"
    path.write_text(json.dumps(samples))
    body = json.dumps({**samples, "rgb_range": "0-255", "format": "json"}).encode()
    expected = _api_detail(
        _http(service_url + "complete-texture", body, {"Content-Type": "application/json"})
    )
    _by_id(browser, "tab-complete").click()
    _by_id(browser, "samples-input").send_keys(str(path))
    _wait(browser, lambda d: "bad_samples.json" in _by_id(d, "samples-text").text, "the file")
    _by_id(browser, "complete").click()
    _wait(browser, _finished("panel-complete"), "the API's answer")
    assert _state(browser, "panel-complete") == "error"
    assert _shown_message(browser, "complete-error") == expected


def test_text_file_and_network_errors_are_shown(browser, service_url, tmp_path):
    with _fresh_tab(browser, service_url):
        text = tmp_path / "notes.txt"
        text.write_text("this is not a photo\n")
        body, headers = _multipart(
            {"side": "auto", "hands": "all", "format": "json", "include": "texture,overlay"},
            {"image": (text.name, text.read_bytes(), "text/plain")},
        )
        expected = _api_detail(_http(service_url + "reconstruct", body, headers))

        _by_id(browser, "image-input").send_keys(str(text))
        _wait(browser, lambda d: _by_id(d, "run").is_enabled(), "the Run button")
        _by_id(browser, "run").click()
        _wait(browser, _finished("panel-reconstruct"), "the API's answer")
        assert _state(browser, "panel-reconstruct") == "error"
        assert _by_id(browser, "error").is_displayed()
        assert _shown_message(browser, "error") == expected
        assert _by_id(browser, "error").text.startswith("415")

        _set_offline(browser, True)
        try:
            _by_id(browser, "run").click()
            _wait(
                browser,
                lambda d: (_shown_message(d, "error") or "").startswith("Network error"),
                "the network error",
            )
        finally:
            _set_offline(browser, False)


def test_box_and_side_are_sent_and_one_hand_is_shown(browser, service_url):
    """hand.jpg with its box drawn, side left: bbox, side=left, hands=one; one left hand."""
    bbox = json.loads((DATA / "hand.json").read_text())["bbox"]
    with Image.open(BOX_PHOTO) as im:
        size = im.size
    with _fresh_tab(browser, service_url):
        _record_requests(browser)
        _by_id(browser, "image-input").send_keys(str(BOX_PHOTO))
        _wait(browser, lambda d: _by_id(d, "run").is_enabled(), "the Run button")
        _drag(browser, _by_id(browser, "photo-canvas"), bbox[:2], bbox[2:], size)
        _choose_side(browser, "left")
        _run(browser)
        assert _state(browser, "panel-reconstruct") == "done", _by_id(browser, "error").text
        sent = _last_sent(browser)
        assert sent["side"] == "left" and sent["hands"] == "one", sent
        assert np.allclose([float(v) for v in sent["bbox"].split(",")], bbox, atol=3), sent
        cards = _cards(browser)
        assert len(cards) == 1
        assert _by_id(browser, "panel-reconstruct").get_attribute("data-hands") == "1"
        assert _card_field(cards[0], "side") == "left"  # the given side overrides
        assert float(_card_field(cards[0], "presence")) >= 0

        # The keypoint layer: the mesh's and the landmark network's keypoints, with a legend.
        _by_id(browser, "show-keypoints").click()
        layer = _by_id(browser, "keypoints-layer")
        assert layer.is_displayed() and _by_id(browser, "keypoints-legend").is_displayed()
        groups = browser.execute_script(
            "return [...document.querySelectorAll('#keypoints g.hand')].map(g => "
            "[g.querySelectorAll('.kp.mesh circle').length, "
            "g.querySelectorAll('.kp.landmarks circle').length])"
        )
        assert groups == [[21, 21]], groups
        assert not _js_errors(browser)


def test_photo_without_a_hand_shows_the_message(browser, service_url, tmp_path):
    """No box and nothing detected: hands=all answers an empty list; the page says so."""
    blank = tmp_path / "blank.png"
    Image.fromarray(np.full((240, 320, 3), 200, np.uint8)).save(blank)
    body, headers = _multipart(
        {"side": "auto", "hands": "all", "include": "none"},
        {"image": (blank.name, blank.read_bytes(), "image/png")},
    )
    status, _, answer = _http(service_url + "reconstruct", body, headers)
    assert status == 200 and json.loads(answer)["hands"] == [], answer[:200]
    with _fresh_tab(browser, service_url):
        _record_requests(browser)
        _by_id(browser, "image-input").send_keys(str(blank))
        _wait(browser, lambda d: _by_id(d, "run").is_enabled(), "the Run button")
        _run(browser)
        assert _state(browser, "panel-reconstruct") == "done", _by_id(browser, "error").text
        sent = _last_sent(browser)
        assert sent["hands"] == "all" and sent["side"] == "auto" and "bbox" not in sent, sent
        assert not _by_id(browser, "error").is_displayed()
        assert _by_id(browser, "no-hands").is_displayed()
        assert _by_id(browser, "no-hands").text == NO_HAND_MESSAGE
        assert _cards(browser) == []
        assert not _js_errors(browser)


def _glb_meshes(glb: bytes) -> int:
    """How many meshes a GLB's JSON chunk (right after the 12-byte header) lists."""
    assert glb[:4] == b"glTF"
    length = int.from_bytes(glb[12:16], "little")
    return len(json.loads(glb[20 : 20 + length])["meshes"])


def test_detected_hands_are_listed(browser, service_url, downloads):
    """No box: a card per hand the service finds (hands=all), the first one selected; the
    GLB download has a mesh per hand."""
    body, headers = _multipart(
        {"side": "auto", "hands": "all", "include": "none"},
        {"image": (DETECT_PHOTO.name, DETECT_PHOTO.read_bytes(), "image/jpeg")},
    )
    status, _, answer = _http(service_url + "reconstruct", body, headers)
    assert status == 200, answer[:200]
    expected = json.loads(answer)["hands"]
    assert expected, f"the detector finds no hand in {DETECT_PHOTO.name}"
    with _fresh_tab(browser, service_url):
        _record_requests(browser)
        _by_id(browser, "image-input").send_keys(str(DETECT_PHOTO))
        _wait(browser, lambda d: _by_id(d, "run").is_enabled(), "the Run button")
        _run(browser)
        assert _state(browser, "panel-reconstruct") == "done", _by_id(browser, "error").text
        sent = _last_sent(browser)
        assert sent["hands"] == "all" and sent["side"] == "auto" and "bbox" not in sent, sent
        cards = _cards(browser)
        assert len(cards) == len(expected)
        assert [_card_field(c, "side") for c in cards] == [h["side"] for h in expected]
        assert [c.get_attribute("aria-selected") for c in cards][0] == "true"
        assert not _by_id(browser, "no-hands").is_displayed()
        natural = browser.execute_script("return document.getElementById('overlay').naturalWidth")
        assert natural > 0, "the shared overlay did not decode"
        boxes = browser.find_elements("css selector", "#keypoints g.hand .hand-box")
        assert len(boxes) == len(expected)
        if len(cards) > 1:  # clicking a card selects that hand
            cards[1].click()
            assert cards[1].get_attribute("aria-selected") == "true"
            assert cards[0].get_attribute("aria-selected") == "false"
            assert "hand 2 of" in _by_id(browser, "viewer-hand").text
            _by_id(browser, "show-all-hands").click()  # the viewer: every hand at once
            assert _by_id(browser, "viewer-hand").text == f"all {len(cards)} hands"

        _by_id(browser, "download-glb").click()
        _wait(browser, lambda d: "Downloaded" in _by_id(d, "status").text, "the GLB download")
        glb = downloads / f"{DETECT_PHOTO.stem}_hands.glb"
        _wait(browser, lambda d: glb.exists(), f"{glb.name} on disk", timeout=10)
        assert _glb_meshes(glb.read_bytes()) == len(expected)
        assert not _js_errors(browser)


def test_page_conventions_match_handtex(browser, service_url):
    """uv.js and viewer.js against handtex: texel centres, per-corner UVs, the frame flip."""
    from handtex.assets.format import load_asset
    from handtex.uv import texel_centres_uv

    with _fresh_tab(browser, service_url):
        asset = load_asset()
        vertices = asset.vertices + [0.0, 0.0, 0.5]
        got = browser.execute_async_script(
            """
            const [vertices, faces, uv, facesUv, done] = arguments;
            Promise.all([import('./static/js/uv.js'), import('./static/js/viewer.js'),
                         import('three')]).then(
              ([u, v, three]) => {
                const g = v.handGeometryArrays(vertices, faces, uv, facesUv);
                const img = new ImageData(4, 3);
                for (let i = 0; i < 12; i++) img.data.set([i, 2 * i, 3 * i, 255], 4 * i);
                const mask = new Uint8Array(12); mask[1] = 1; mask[10] = 1;
                done({position: Array.from(g.position), uv: Array.from(g.uv),
                      normal: Array.from(g.normal), centre: u.texelCentreUv(2, 1, 3, 4),
                      texel: u.uvToTexel(0.375, 1 / 6, 3, 4),
                      samples: u.samplesFromMask(img, mask),
                      range: [u.guessRgbRange([[0.2, 1, 0]]), u.guessRgbRange([[3, 0, 0]])],
                      three: three.REVISION});
              }, (e) => done({error: String(e)}));
            """,
            vertices.tolist(),
            asset.faces.tolist(),
            asset.uvs.tolist(),
            asset.faces_uv.tolist(),
        )
        assert "error" not in got, got
        flip = np.array([1.0, -1.0, -1.0])
        np.testing.assert_allclose(
            np.reshape(got["position"], (-1, 3, 3)), (vertices * flip)[asset.faces], atol=1e-6
        )
        np.testing.assert_allclose(
            np.reshape(got["uv"], (-1, 3, 2)), asset.uvs[asset.faces_uv], atol=1e-6
        )
        p = vertices * flip  # area-weighted vertex normals, the reference
        face_normals = np.cross(
            p[asset.faces[:, 1]] - p[asset.faces[:, 0]], p[asset.faces[:, 2]] - p[asset.faces[:, 0]]
        )
        vertex_normals = np.zeros_like(p)
        for k in range(3):
            np.add.at(vertex_normals, asset.faces[:, k], face_normals)
        vertex_normals /= np.linalg.norm(vertex_normals, axis=1, keepdims=True)
        np.testing.assert_allclose(
            np.reshape(got["normal"], (-1, 3, 3)), vertex_normals[asset.faces], atol=1e-4
        )

        centres = texel_centres_uv(3, 4)
        np.testing.assert_allclose(got["centre"], centres[2, 1])
        assert got["texel"] == [2, 1]
        np.testing.assert_allclose(got["samples"]["uv"], [centres[0, 1], centres[2, 2]])
        assert got["samples"]["rgb"] == [[1, 2, 3], [10, 20, 30]]
        assert got["range"] == ["0-1", "0-255"]
        assert got["three"] == THREE_VERSION.split(".")[1], (
            "three.js REVISION differs from VERSIONS"
        )


def test_api_key_is_asked_for_and_sent(browser, model_dir, photo, tmp_path):
    """With HANDTEX_API_KEY set, Run shows the 401 message; with the key entered, it works."""
    with _serve(model_dir, tmp_path / "service.log", api_key="demo-key") as url:
        body, headers = _multipart({"side": "right"}, {"image": ("a.png", b"", "image/png")})
        expected = _api_detail(_http(url + "reconstruct", body, headers))
        with _fresh_tab(browser, url):
            _by_id(browser, "image-input").send_keys(str(photo[0]))
            _wait(browser, lambda d: _by_id(d, "run").is_enabled(), "the Run button")
            _by_id(browser, "run").click()
            _wait(browser, _finished("panel-reconstruct"), "the 401")
            assert _state(browser, "panel-reconstruct") == "error"
            assert _shown_message(browser, "error") == expected
            assert _by_id(browser, "error").text.startswith("401")

            browser.find_element("css selector", ".settings summary").click()
            _by_id(browser, "api-key").send_keys("demo-key\t")  # stored on change
            try:
                _by_id(browser, "run").click()
                # the 401 state is still there until the new answer: wait for "done" itself
                _wait(browser, lambda d: _state(d, "panel-reconstruct") == "done", "the result")
                assert not _by_id(browser, "error").is_displayed()
            finally:
                browser.execute_script("localStorage.clear()")
