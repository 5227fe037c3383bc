# `make demo` and `make test` create (or reuse) the virtual environment in .venv themselves.
VENV ?= .venv
PYTHON := $(VENV)/bin/python
STAMP := $(VENV)/.installed
DOCS_STAMP := $(VENV)/.docs-installed

.PHONY: demo test lint docs bench paper-table clean

$(STAMP): pyproject.toml
	test -x $(PYTHON) || python3 -m venv $(VENV)
	$(PYTHON) -m pip install --quiet --upgrade pip
	# The CPU build of torch first: an open torch requirement would pull a multi-GB CUDA build.
	$(PYTHON) -c "import torch" 2>/dev/null || $(PYTHON) -m pip install --quiet torch==2.13.0
	# Every extra the test suite uses: cluster (the benchmark as Ray tasks; Ray pinned to the tested release, a wheel
	# on disk here: an open range would download the newest), study (the browser test serves a study to headless
	# chromium), offline (Minari datasets and d3rlpy's learners), sumo (LaneChangeSumo-v0).
	$(PYTHON) -m pip install --quiet -e ".[dev,zoo,bench,cluster,study,offline,sumo]" "ray==2.58.0"
	# d3rlpy (the offline benchmark's peers) pins gymnasium==1.0.0, which would replace the project's gymnasium:
	# installed without its requirements, which the offline extra lists (tests/test_offline_peers.py checks the
	# parts used with gymnasium 1.4).
	$(PYTHON) -m pip install --quiet --no-deps "d3rlpy==2.8.1"
	touch $(STAMP)

demo: $(STAMP)
	$(PYTHON) -m sb3_adherence.demo

lint: $(STAMP)
	$(VENV)/bin/ruff check .

test: lint
	# A pytest worker per logical CPU (pytest-xdist): the suite's time is mostly training runs, one process each;
	# the 15 slowest tests are listed, to keep the suite under 10 minutes on 2 cores.
	$(PYTHON) -m pytest -n logical --dist worksteal --durations=15

$(DOCS_STAMP): $(STAMP)
	$(PYTHON) -m pip install --quiet -e ".[docs]"
	touch $(DOCS_STAMP)

# The Sphinx site in docs/_build/html; a warning (a broken link, a docstring Sphinx cannot read) fails the build.
docs: $(DOCS_STAMP)
	# The API pages are written anew, so a module renamed or removed since the last build leaves no stale page.
	rm -rf docs/generated
	$(PYTHON) -m sphinx -W --keep-going -b html docs docs/_build/html

bench: $(STAMP)
	$(PYTHON) -m benchmarks.train_overhead

clean:
	rm -rf $(VENV) logs .pytest_cache .ruff_cache docs/_build docs/generated
