"""The docs and the playground in a real headless browser (Debian's chromium via Playwright):
every asset comes from the service (requests to any other host are refused), Swagger UI lists
the operations and its "Try it out" renders an image, ReDoc renders, the playground shows the
colour image and a false-colour depth view."""

from __future__ import annotations

import shutil
from urllib.parse import urlparse

import pytest

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    "--disable-dev-shm-usage",
]


@pytest.fixture(scope="module")
def browser():
    sync_api = pytest.importorskip("playwright.sync_api")
    if not shutil.which("chromium") and not __import__("os").path.exists(CHROMIUM):
        pytest.skip("Debian chromium is not installed (make install adds it)")
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=ARGS)
        yield b
        b.close()


@pytest.fixture
def page(browser, service):
    context = browser.new_context()
    page = context.new_page()
    foreign: list[str] = []
    local = urlparse(service.url).netloc

    def route(r):
        url = urlparse(r.request.url)
        if url.scheme in ("http", "https") and url.netloc != local:
            foreign.append(r.request.url)
            return r.abort()
        return r.continue_()

    page.route("**/*", route)
    errors: list[str] = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.foreign = foreign
    page.errors = errors
    yield page
    context.close()


def test_swagger_ui_lists_operations_and_try_it_out_renders(page, service):
    page.goto(service.url + "/docs")
    page.wait_for_selector(".opblock-summary-path", timeout=20000)
    paths = page.locator(".opblock-summary-path").all_inner_texts()
    for expected in ("/v1/render", "/v1/jobs", "/v1/jobs/{job_id}", "/render", "/healthz"):
        assert any(p.replace("\u200b", "") == expected for p in paths), paths
    block = page.locator("#operations-render-render_now_v1_render_post")
    block.locator(".opblock-summary").click()
    block.locator("button.try-out__btn").click()
    block.locator("button.execute").click()
    image = block.locator(".responses-wrapper img").first
    image.wait_for(timeout=30000)
    page.wait_for_function(
        "el => el.complete && el.naturalWidth > 0", arg=image.element_handle(), timeout=30000
    )
    assert image.evaluate("el => [el.naturalWidth, el.naturalHeight]") == [256, 256]
    status = block.locator(".live-responses-table tbody .response-col_status").first.inner_text()
    assert status.strip().startswith("200")
    assert page.foreign == [] and page.errors == []


def test_redoc_renders_offline(page, service):
    page.goto(service.url + "/redoc")
    page.wait_for_selector(
        "text=Render now; the response body is the image", timeout=30000, state="attached"
    )
    assert page.locator("text=Drake's glTF render-server protocol").count() >= 1
    assert page.locator("h1").first.inner_text().startswith("Render service")
    assert page.foreign == []


def test_playground_renders_colour_and_depth(page, service):
    page.goto(service.url + "/")
    page.fill("#width", "160")
    page.fill("#height", "120")
    page.click("#render")
    page.wait_for_selector("body[data-state=done]", timeout=60000, state="attached")
    assert page.evaluate("[$('color').naturalWidth, $('color').naturalHeight]") == [160, 120]
    pixels = page.evaluate("""() => {
        const c = document.getElementById('depth');
        const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
        const at = (x, y) => Array.from(d.slice(4 * (y * c.width + x), 4 * (y * c.width + x) + 4));
        return {size: [c.width, c.height], centre: at(80, 60), corner: at(0, 0),
                near: Number(c.dataset.near), far: Number(c.dataset.far)};
    }""")
    assert pixels["size"] == [160, 120]
    assert pixels["centre"][3] == 255 and pixels["corner"] == [0, 0, 0, 0]
    # the example scene's visible depths lie between 1 m and 6 m from the camera
    assert 1000 < pixels["near"] < pixels["far"] < 6000
    assert "triangles" in page.inner_text("#status")
    assert page.foreign == [] and page.errors == []


def test_playground_shows_problem_detail(page, service):
    page.goto(service.url + "/")
    page.fill("#scene-text", '{"meshes": [{"type": "cube", "material": 3}]}')
    page.click("#render")
    page.wait_for_selector("body[data-state=error]", timeout=30000, state="attached")
    assert "422" in page.inner_text("#status")


def test_playground_uploads_a_glb(page, service, tmp_path):
    pytest.importorskip("renderer.scene.gltf")
    from tests.service.scenes import glb_bytes, gltf_document, quad

    doc, blob = gltf_document([(*quad(-2.0, 0.5), [0.0, 1.0, 0.0, 1.0])], uri_mode="glb")
    path = tmp_path / "quad.glb"
    path.write_bytes(glb_bytes(doc, blob))
    page.goto(service.url + "/")
    page.fill("#width", "64")
    page.fill("#height", "64")
    page.set_input_files("#scene-file", str(path))
    page.click("#render")
    page.wait_for_selector("body[data-state=done]", timeout=60000, state="attached")
    centre = page.evaluate("""() => {
        const img = document.getElementById('color');
        const c = document.createElement('canvas'); c.width = 64; c.height = 64;
        const g = c.getContext('2d'); g.drawImage(img, 0, 0);
        return Array.from(g.getImageData(32, 32, 1, 1).data);
    }""")
    assert centre == [0, 255, 0, 255]  # the unlit green quad, uploaded as a file
    near = page.evaluate("Number(document.getElementById('depth').dataset.near)")
    assert near == 2000  # 2 m, from the 16-bit depth PNG decoded in the page
    assert page.foreign == [] and page.errors == []
