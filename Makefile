# Two commands: `make serve` and `make test` install everything they need first.
PYTHON ?= python3.11
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
APT_PACKAGES := chromium openexr pngcheck

.PHONY: install system-packages serve test lint bench conformance openapi clean

$(STAMP): pyproject.toml
	@command -v $(PYTHON) >/dev/null || PYTHON=python3; \
	test -x $(PY) || $$( command -v $(PYTHON) || command -v python3 ) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[dev]'
	@touch $(STAMP)

install: $(STAMP) system-packages

# Debian packages the tests use (a headless browser, EXR and PNG checkers); skipped when present.
system-packages:
	@missing=""; \
	for p in $(APT_PACKAGES); do dpkg -s $$p >/dev/null 2>&1 || missing="$$missing $$p"; done; \
	if [ -n "$$missing" ]; then \
	  if [ "$$(id -u)" = 0 ]; then SUDO=""; else SUDO="sudo"; fi; \
	  echo "installing Debian packages:$$missing"; \
	  $$SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq --no-install-recommends $$missing >/dev/null; \
	fi

serve: install
	$(PY) -m renderer --demo out/demo.png

test: install
	$(PY) -m ruff check renderer service tests bench
	$(PY) -m pytest

lint: $(STAMP)
	$(PY) -m ruff check renderer service tests bench
	$(PY) -m ruff format --check renderer service tests bench

bench: install
	$(PY) bench/run.py

# Renders every glTF sample model and writes conformance/contact_sheet.png beside the references.
conformance: $(STAMP)
	$(PY) bench/conformance.py ../shared/gltf-samples --out conformance

clean:
	rm -rf $(VENV) out bench/out
