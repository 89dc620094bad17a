# Every target builds .venv on first use, so a fresh clone needs only `make`.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
# the browser tests (tests/test_view.py) drive Debian's Chromium: Playwright's own download is unreachable
CHROMIUM := /usr/bin/chromium
# the container tests (tests/test_containers.py) run podman with runc, as root, with the engine settings
# of docker/podman/containers.conf (runc, cgroupfs, no default ulimits), never the machine's own
export CONTAINERS_CONF := $(CURDIR)/docker/podman/containers.conf
CONTAINER_TOOLS := podman runc debootstrap

.PHONY: test test-fast demo bench figures clean container-engine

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

# podman, runc and debootstrap from Debian, as root; elsewhere the container tests skip with the reason
# (under CI=true they fail instead)
container-engine:
	@missing=""; for t in $(CONTAINER_TOOLS); do PATH="$$PATH:/usr/sbin:/sbin" command -v $$t >/dev/null || missing="$$missing $$t"; done; \
	if [ -z "$$missing" ]; then :; \
	elif [ "$$(id -u)" = 0 ]; then \
		apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $(CONTAINER_TOOLS); \
	else \
		echo "not root: the container tests will be skipped (they need:$$missing; 'sudo apt-get install $(CONTAINER_TOOLS)')" >&2; \
	fi

test: $(STAMP) $(CHROMIUM) container-engine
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
