# Every target builds .venv on first use, so a fresh clone needs only `make`.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
# the browser tests (tests/test_view.py) drive Debian's Chromium: Playwright's own download is unreachable
CHROMIUM := /usr/bin/chromium

.PHONY: test test-fast demo bench figures clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test,plots]'
	touch $(STAMP)

$(CHROMIUM):
	@if [ "$$(id -u)" = 0 ]; then \
		apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium; \
	else \
		echo "the browser tests need Debian's Chromium at $(CHROMIUM): run 'sudo apt-get install chromium'" >&2; \
		exit 1; \
	fi

test: $(STAMP) $(CHROMIUM)
	$(BIN)/python -m pytest -q

test-fast: $(STAMP)
	$(BIN)/python -m pytest -q -m fast

demo: $(STAMP)
	$(BIN)/quadswarm demo --out-dir out

figures: $(STAMP)
	$(BIN)/quadswarm figures --out-dir out/figures

bench: $(STAMP)
	$(BIN)/python -m tests.bench

clean:
	rm -rf $(VENV) out build *.egg-info
