"""The docs and the playground in a real headless browser (Debian's chromium via Playwright):
every asset comes from the service (requests to any other host are refused), Swagger UI lists
the operations and its "Try it out" renders an image, ReDoc renders, the playground shows the
colour image and a false-colour depth view."""

from __future__ import annotations

import shutil
from pathlib import Path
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


ARTIFACTS = Path(__file__).resolve().parents[2] / "test-artifacts"


def shot(page, name: str) -> None:
    """A screenshot kept as a test artefact (test-artifacts/, git-ignored)."""
    ARTIFACTS.mkdir(exist_ok=True)
    path = ARTIFACTS / f"playground-{name}.png"
    page.screenshot(path=str(path), full_page=True)
    print(f"screenshot: {path}")


def open_playground(page, service):
    renders: list[str] = []
    page.on("request", lambda r: renders.append(r.url) if "/v1/render" in r.url else None)
    page.goto(service.url + "/")
    page.wait_for_selector("body[data-schema=ready]", timeout=20000, state="attached")
    page.renders = renders
    return page


def render_and_wait(page, state: str = "done") -> None:
    before = len(page.renders)
    page.evaluate("document.body.dataset.state = 'idle'")
    page.click("#render")
    page.wait_for_selector(f"body[data-state={state}]", timeout=60000, state="attached")
    assert len(page.renders) == before + 1  # one request per render, every output in it


def test_playground_example_render(page, service):
    """Before the first render nothing image-like shows (no broken-image icon); a render is
    one request bringing every output: the colour image, a false-colour depth view, a
    download link per output, and a line saying what was rendered; dragging orbits."""
    open_playground(page, service)
    assert page.locator("#color").is_hidden() and page.locator("#depth").is_hidden()
    assert page.locator("#problem").is_hidden()
    # every RenderSettings field but the playground's own (camera, environment, outputs,
    # format) has a control generated from the served schema
    for name in (
        "width",
        "height",
        "shading",
        "samples",
        "reflectance",
        "visibility",
        "interpolation",
        "texture_filter",
        "cull_backfaces",
        "shadows",
        "ambient",
        "headlight",
        "background",
        "color_space",
        "scene",
    ):
        assert page.locator(f"#settings-form #{name}").count() == 1, name
    assert page.input_value("#azimuth") == "45" and page.input_value("#elevation") == "30"
    page.fill("#width", "160")
    page.fill("#height", "120")
    render_and_wait(page)
    assert page.evaluate("[$('color').naturalWidth, $('color').naturalHeight]") == [160, 120]
    pixels = page.evaluate("""() => {
        const c = document.getElementById('depth');
        const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
        const at = (x, y) => Array.from(d.slice(4 * (y * c.width + x), 4 * (y * c.width + x) + 4));
        return {size: [c.width, c.height], centre: at(80, 60), corner: at(0, 0),
                near: Number(c.dataset.near), far: Number(c.dataset.far)};
    }""")
    assert pixels["size"] == [160, 120] and pixels["centre"][3] == 255
    assert 0 < pixels["near"] < pixels["far"] < 20000
    links = page.eval_on_selector_all("#downloads a", "as => as.map(a => a.download)")
    assert sorted(links) == sorted(
        ["color.png", "depth.png", "depth.exr", "image.exr", "label.png", "normal.exr"]
    )
    said = page.inner_text("#rendering")
    assert "scene JSON in the text box" in said and "orbit 45° / 30°" in said
    assert "triangles" in page.inner_text("#status")
    shot(page, "example")
    box = page.locator("#color").bounding_box()
    page.mouse.move(box["x"] + 80, box["y"] + 60)
    page.mouse.down()
    page.mouse.move(box["x"] + 40, box["y"] + 80, steps=4)
    before = len(page.renders)
    page.evaluate("document.body.dataset.state = 'idle'")
    page.mouse.up()
    page.wait_for_selector("body[data-state=done]", timeout=60000, state="attached")
    assert len(page.renders) == before + 1
    assert page.input_value("#azimuth") == "65" and page.input_value("#elevation") == "40"
    assert page.foreign == [] and page.errors == []


def test_playground_error_clears_the_images(page, service):
    """A failed render: the problem at the top (status, title, each loc: msg), the previous
    images gone."""
    open_playground(page, service)
    page.fill("#width", "64")
    page.fill("#height", "48")
    render_and_wait(page)
    assert page.locator("#color").is_visible()
    page.fill("#scene-text", '{"meshes": [{"type": "cube", "material": 3}]}')
    render_and_wait(page, "error")
    problem = page.locator("#problem")
    assert problem.is_visible()
    text = problem.inner_text()
    assert text.startswith("422 Invalid scene") and "scene.meshes.0.material" in text, text
    top = page.evaluate("document.getElementById('problem').getBoundingClientRect().top")
    assert top < 40  # the first thing in the page
    assert page.locator("#color").is_hidden() and page.locator("#result").is_hidden()
    assert page.evaluate("$('color').getAttribute('src')") is None
    shot(page, "error")
    page.fill("#width", "0")  # an invalid setting, named by its loc
    page.fill("#scene-text", '{"meshes": [{"type": "cube"}]}')
    render_and_wait(page, "error")
    assert "settings.width" in page.inner_text("#problem")
    assert page.foreign == [] and page.errors == []


def test_playground_upload_of_a_multi_file_gltf(page, service):
    """The example lamp: its .gltf with the bin and both textures as assets; the page says it
    renders the uploaded file and its assets, and the text box is disabled."""
    lamp = Path(__file__).resolve().parents[2] / "examples" / "lamp"
    open_playground(page, service)
    page.fill("#width", "96")
    page.fill("#height", "96")
    page.set_input_files("#scene-file", str(lamp / "lamp.gltf"))
    page.set_input_files(
        "#asset-files", [str(lamp / n) for n in ("lamp.bin", "base_color.png", "normal.png")]
    )
    assert page.is_checked("#source-file") and page.is_disabled("#scene-text")
    render_and_wait(page)
    said = page.inner_text("#rendering")
    assert "uploaded file lamp.gltf with 3 asset(s)" in said, said
    assert page.evaluate("[$('color').naturalWidth, $('color').naturalHeight]") == [96, 96]
    shot(page, "upload")
    page.set_input_files("#asset-files", [str(lamp / "lamp.bin")])  # textures left out
    render_and_wait(page, "error")
    text = page.inner_text("#problem")
    assert "base_color.png" in text and "normal.png" in text, text
    assert page.foreign == [] and page.errors == []


def test_playground_compare_two_settings(page, service):
    """Keep a render as A, change a setting, render B: both side by side, and a table of the
    settings that differ."""
    open_playground(page, service)
    page.fill("#width", "96")
    page.fill("#height", "72")
    render_and_wait(page)
    page.click("#keep")
    page.select_option("#shading", '"flat"')
    page.select_option("#environment", "sky")
    render_and_wait(page)
    assert page.locator("#compare").is_visible()
    sizes = page.evaluate(
        "[$('compare-a').naturalWidth, $('compare-b').naturalWidth, $('compare-a').src !="
        " $('compare-b').src]"
    )
    assert sizes == [96, 96, True]
    rows = page.eval_on_selector_all(
        "#compare-diff tr", "rs => rs.map(r => Array.from(r.cells).map(c => c.textContent))"
    )
    assert ["shading", '"phong"', '"flat"'] in rows, rows
    assert any(r[0] == "environment" for r in rows), rows
    shot(page, "compare")
    assert page.foreign == [] and page.errors == []


def test_swagger_multipart_settings_is_a_text_field(page, service):
    page.goto(service.url + "/docs")
    page.wait_for_selector(".opblock-summary-path", timeout=20000)
    block = page.locator("#operations-render-render_now_v1_render_post")
    block.locator(".opblock-summary").click()
    block.locator("button.try-out__btn").click()
    block.locator(".opblock-section-request-body select").first.select_option("multipart/form-data")
    page.wait_for_timeout(300)
    inputs = block.locator(".opblock-section-request-body").evaluate(
        """el => Object.fromEntries(Array.from(el.querySelectorAll('tr')).filter(r =>
            r.querySelector('.parameter__name')).map(r => [
            r.querySelector('.parameter__name').textContent.replace(/[^a-z]/g, ''),
            r.querySelector('input').type]))"""
    )
    assert inputs == {"scene": "file", "assets": "file", "settings": "text"}, inputs


def _sheet_and_wait(page, state: str = "done") -> None:
    page.evaluate("document.body.dataset.state = 'idle'")
    page.click("#compare-sheet")
    page.wait_for_selector(f"body[data-state={state}]", timeout=60000, state="attached")


def test_playground_compare_sheet_of_a_preset_and_of_variants(page, service):
    """The compare view: a preset (listed from the service's own schema) gives one sheet of
    every value in one request, as big as the layout says; a bad variant is named."""
    from renderer.compare import preset_values, sheet_layout

    compares: list[str] = []
    page.on("request", lambda r: compares.append(r.url) if "/v1/compare" in r.url else None)
    open_playground(page, service)
    page.fill("#width", "64")
    page.fill("#height", "48")
    presets = page.eval_on_selector_all("#sheet-preset option", "os => os.map(o => o.value)")
    assert presets[1:] == [
        "shading",
        "texture_filter",
        "interpolation",
        "visibility",
        "reflectance",
    ]
    page.select_option("#sheet-preset", "shading")
    assert page.is_disabled("#sheet-variants")
    _sheet_and_wait(page)
    (height, width), _ = sheet_layout([(48, 64)] * len(preset_values("shading")))
    size = page.evaluate("[$('sheet-image').naturalWidth, $('sheet-image').naturalHeight]")
    assert size == [width, height] and len(compares) == 1
    count = len(preset_values("shading"))
    assert f"{count} variants of shading" in page.inner_text("#sheet-caption")
    shot(page, "compare-sheet")
    page.select_option("#sheet-preset", "")
    page.fill("#sheet-variants", '[{"shading": "flat"}, {"shading": "glossy"}]')
    page.fill("#sheet-columns", "2")
    _sheet_and_wait(page, "error")
    assert "variants.1.shading" in page.inner_text("#problem")
    assert page.locator("#sheet").is_hidden()
    page.fill("#sheet-variants", '[{"shading": "flat"}, {"samples": 4}]')
    _sheet_and_wait(page)
    (height, width), _ = sheet_layout([(48, 64)] * 2, 2)
    assert page.evaluate("$('sheet-image').naturalWidth") == width
    assert page.foreign == [] and page.errors == []
