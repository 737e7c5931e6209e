# The two commands of the README:
#   make run    the main job: installs everything, then runs the default co-simulation into results/
#   make test   installs everything, then runs the C++ tests (ctest) and the Python tests (pytest)
# Everything is installed into a private virtual environment (.venv); Eigen comes from PyPI
# (cmeel-eigen) as a build requirement, GoogleTest from the system when present.

PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
SOURCES := $(shell find fmu_src python_harness tests/cpp -type f \( -name '*.cpp' -o -name '*.hpp' -o -name '*.py' -o -name '*.json' \)) CMakeLists.txt pyproject.toml
OUT    ?= results

.PHONY: install run test test-cpp test-python bench clean

$(VENV)/.installed: $(SOURCES)
	@dpkg -s libgtest-dev >/dev/null 2>&1 || { apt-get update -qq && apt-get install -y -qq libgtest-dev; } || \
	  echo "warning: could not install libgtest-dev; the C++ tests will be missing"
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet ".[test]"
	@touch $@

install: $(VENV)/.installed

# The main job: the full vehicle at 300 km/h for 1 s on the default track with the ISO 3095
# roughness (co-simulation with the track FMU), then the track analysis of the same track.
run: install
	$(VENV)/bin/slabtrack simulate --out $(OUT)
	$(VENV)/bin/slabtrack analyse --out $(OUT)/track

# ctest runs the GoogleTest binary that the same scikit-build-core build produced.
test-cpp: install
	@dir=$$(dirname $$(ls -t build/*/CTestTestfile.cmake 2>/dev/null | head -1) 2>/dev/null); \
	if [ -z "$$dir" ] || [ ! -f "$$dir/CTestTestfile.cmake" ]; then echo "error: no C++ test build found (is GoogleTest installed?)"; exit 1; fi; \
	ctest --test-dir "$$dir" --output-on-failure

# pytest exit code 5 means that no test ran: that is a failure here, never a pass.
test-python: install
	@$(PY) -m pytest tests/python -q -ra --durations=15; rc=$$?; \
	if [ $$rc -eq 5 ]; then echo "error: pytest collected no tests"; exit 1; fi; exit $$rc

test: test-cpp test-python

bench: install
	$(PY) benchmarks/run.py

clean:
	rm -rf build $(VENV) $(OUT)
