# GuideNav. `make demo` runs the simulated teach-and-repeat demo; `make test` runs the tests.
VENV   ?= .venv
PY     := $(VENV)/bin/python
PIP    := $(PY) -m pip
STAMP  := $(VENV)/.guidenav-installed
export MUJOCO_GL ?= egl
export PYOPENGL_PLATFORM ?= egl
# The real datasets (docs/REAL_DATA.md) are the folder $GUIDENAV_DATA names; the tests that need
# them skip without it. Where it is unset, a data folder at ../shared/data is taken if there is one.
GUIDENAV_DATA ?= $(wildcard $(CURDIR)/../shared/data)
ifneq ($(GUIDENAV_DATA),)
export GUIDENAV_DATA
endif

.PHONY: install demo test experiments-test bench results lint clean

install: $(STAMP)

$(STAMP): pyproject.toml scripts/install_system.sh scripts/install_cyclonedds.sh
	bash scripts/install_system.sh
	test -x $(PY) || python3 -m venv $(VENV)
	$(PIP) install -q --upgrade pip
	# CPU torch from this disk; a plain `torch` requirement would pull a multi-GB CUDA build.
	$(PIP) install -q torch==2.13.0
	# every extra: a robot needs none of sim, review and eval (pyproject.toml), development all
	$(PIP) install -q -e ".[dev,rerun,sim,review,eval]"
	bash scripts/install_cyclonedds.sh $(PY)
	# unitree_sdk2py pins its own cyclonedds; keep our 0.10.2 build.
	$(PIP) install -q --no-deps "unitree-sdk2==1.0.1"
	touch $(STAMP)

demo: install
	$(VENV)/bin/guidenav demo

# Three processes. The simulator's tests: MuJoCo's offscreen GL context crashed (SIGSEGV) when it
# was created late in one long process that had run the whole suite before it. The DDS tests
# (ROS 2 and the Go2 over real Cyclone DDS on loopback): the long process crashed (SIGSEGV, with
# no Python frame reported) shortly after them, once in CI and once in five local runs. A likely
# cause, since removed: match-count Listeners whose ctypes callbacks the GC freed while their C
# entities lived on (transport/participant.py says how). Their DDS threads keep a process of
# their own all the same, so a crash in native code cannot take the rest of the suite with it.
DDS_TESTS = tests/robots/test_ros2_dds.py tests/robots/test_ros2_node.py tests/robots/test_ros2_repeat_records.py tests/robots/test_go2_sport.py tests/robots/test_go2_state_gate.py tests/sources/test_go2_camera_source.py

test: install
	$(PY) -m pytest -q --ignore=tests/sim $(addprefix --ignore=,$(DDS_TESTS))
	$(PY) -m pytest -q $(DDS_TESTS)
	$(PY) -m pytest -q tests/sim

# The trials, traces and plots of experiments/ (experiments/README.md), apart from `make test`.
experiments-test: install
	$(PY) -m pytest -q experiments/tests

bench: install
	$(PY) bench/teach.py
	$(PY) bench/localize.py
	$(PY) bench/repeat.py
	$(PY) bench/network.py

# Every figure of docs/RESULTS.md measured again (hours on 2 cores), then the page rendered from
# the JSONs; `$(PY) experiments/results.py --only NAME` runs one, `--render` none.
results: install
	$(PY) experiments/results.py

lint: install
	$(VENV)/bin/ruff check src tests bench experiments

clean:
	rm -rf $(VENV) demo_out .pytest_cache
