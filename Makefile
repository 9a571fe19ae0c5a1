PYTHON ?= python3.11
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: test test-slow demo lint bench browser clean

$(PY):
	$(PYTHON) -m venv $(VENV)

$(STAMP): $(PY) pyproject.toml
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev,sim]'
	# MAVProxy for the router test, without its GUI dependencies (opencv-python, wx, vtk):
	# its router needs only pymavlink, pyserial and numpy, and the dev extra's two below.
	$(PY) -m pip install --quiet --no-deps 'MAVProxy==1.8.75'
	touch $(STAMP)

test: $(STAMP)
	$(PY) -m pytest -q

test-slow: $(STAMP)
	$(PY) -m pytest -q -m slow

# Three agent processes over Zenoh on loopback, fed by the simulator (SUMO traffic, MAVLink
# over UDP, a rendered video per drone through each agent's ONNX detector), with the live
# monitor and the final scores. Half real time: three detectors share two cores. It keeps its
# run folder, DEMO_DIR (the previous demo's is replaced), with the dashboard's H.264 video and
# snapshot in it; `skyrelay export DEMO_DIR ...`, `od` and `render-run` read it again. While
# the agents run, the live map is at http://DEMO_WEB/ (its line `fleet: live map: URL`).
DEMO_DIR ?= runs/demo
DEMO_WEB ?= 127.0.0.1:8765
demo: $(STAMP)
	$(VENV)/bin/skyrelay fleet --drones 3 --scenario overtaking --duration 40 --mode frames --speed 0.5 \
		--work $(DEMO_DIR) --overwrite --video $(DEMO_DIR)/dashboard.mp4 --web $(DEMO_WEB)

# Chromium for the web map's browser test (tests/agent/test_web_browser.py), from Debian's
# packages; nothing when a chromium is already on PATH. CI runs as root; elsewhere, sudo.
browser:
	command -v chromium >/dev/null || { $(if $(filter 0,$(shell id -u)),,sudo) apt-get update -qq && \
		$(if $(filter 0,$(shell id -u)),,sudo) apt-get install -y -qq --no-install-recommends chromium; }

bench: $(STAMP)
	$(PY) -m bench.handover

lint: $(STAMP)
	$(VENV)/bin/ruff check .

clean:
	rm -rf $(VENV) build *.egg-info
