# Two commands: `make serve` and `make test` install everything they need first.
PYTHON ?= python3.11
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
KERNELS_STAMP := $(VENV)/.kernels
APT_PACKAGES := chromium openexr pngcheck libegl1 libegl-mesa0 postgresql

.PHONY: install system-packages serve test lint bench conformance conformance-docs openapi lecture clean

$(STAMP): pyproject.toml
	test -x $(PY) || $$(command -v $(PYTHON) || command -v python3) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[dev]'
	@touch $(STAMP)

# numba's on-disk cache, compiled in 2 processes (no render pays a compile), again whenever a
# renderer source changes (renderer/kernel_cache.py drops the kernels a change made stale).
$(KERNELS_STAMP): $(STAMP) $(shell find renderer -name '*.py')
	$(PY) -m renderer --compile-kernels 2
	@touch $(KERNELS_STAMP)

install: $(KERNELS_STAMP) system-packages

# Debian packages the tests use (a headless browser, EXR and PNG checkers, PostgreSQL for the
# shared job store's tests); skipped when present.
system-packages:
	@missing=""; \
	for p in $(APT_PACKAGES); do dpkg -s $$p >/dev/null 2>&1 || missing="$$missing $$p"; done; \
	if [ -n "$$missing" ]; then \
	  if [ "$$(id -u)" = 0 ]; then SUDO=""; else SUDO="sudo"; fi; \
	  echo "installing Debian packages:$$missing"; \
	  $$SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq --no-install-recommends $$missing >/dev/null; \
	fi

# The service on 127.0.0.1:8000: a local worker pool, jobs stored under ./data.
serve: install
	RENDER_DATA_DIR=$${RENDER_DATA_DIR:-./data} $(PY) -m service --host 127.0.0.1 --port 8000

# Regenerates the committed OpenAPI document (a test fails while it differs from the app's).
openapi: $(STAMP)
	$(PY) -m service.api.openapi_export openapi/openapi.json

test: install
	$(PY) -m ruff check renderer service tests bench
	$(PY) -m pytest -n 2 --dist loadfile  # two processes (the suite mostly waits on real services), a module in one: its services start once

lint: $(STAMP)
	$(PY) -m ruff check renderer service tests bench
	$(PY) -m ruff format --check renderer service tests bench

# The llvmpipe peer (../shared/peer) is a measuring tool beside the project, set up here into
# bench/out/peer with its own venv; without it only our own times are measured.
PEER_SRC ?= ../shared/peer
PEER_DIR := bench/out/peer
PEER_APT := libegl1 libegl-mesa0 libgl1-mesa-dri libgbm1 libgl1

$(PEER_DIR)/.venv/.installed:
	@if [ -d $(PEER_SRC) ]; then \
	  $(MAKE) --no-print-directory system-packages APT_PACKAGES="$(PEER_APT)"; \
	  rm -rf $(PEER_DIR) && mkdir -p bench/out && cp -r $(PEER_SRC) $(PEER_DIR) && chmod -R u+w $(PEER_DIR); \
	  $$(command -v $(PYTHON) || command -v python3) -m venv $(PEER_DIR)/.venv; \
	  $(PEER_DIR)/.venv/bin/pip install -q moderngl==5.13.0 glcontext==3.1.0 pygltflib==1.16.5 numpy pillow; \
	  touch $@; \
	else echo "no peer at $(PEER_SRC): measuring our renderer only"; fi

bench: install $(PEER_DIR)/.venv/.installed
	@if [ -x $(PEER_DIR)/.venv/bin/python ]; then \
	  $(PY) bench/run.py --peer-python $(PEER_DIR)/.venv/bin/python --peer-dir $(PEER_DIR) --write BENCHMARKS.md; \
	else $(PY) bench/run.py --write BENCHMARKS.md; fi

# Renders every glTF sample model framed like its Khronos screenshot, scores it (PSNR, SSIM):
# conformance/results.json and contact_sheet.png. conformance-docs also rewrites docs/gltf.md's
# table and docs/conformance.jpg.
conformance: $(STAMP)
	$(PY) bench/conformance.py ../shared/gltf-samples --out conformance

conformance-docs: $(STAMP)
	$(PY) bench/conformance.py ../shared/gltf-samples --out conformance --write-docs

# docs/lecture.md and its pictures (docs/lecture/*.png), rendered from the topics' requests.
lecture: $(STAMP)
	$(PY) docs/make_lecture.py

clean:
	rm -rf $(VENV) out bench/out
