# scp-wbc: two commands do all the set-up.
#   make demo   create .venv if needed, install, run one SCP episode on the windscreen
#   make test   create .venv if needed, install, run the test-suite
PYTHON ?= python3
VENV   ?= .venv
PY      = $(VENV)/bin/python
STAMP   = $(VENV)/.installed

.PHONY: demo test venv bench eval clean-venv

$(STAMP): pyproject.toml constraints.txt
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	# torch first, from the CPU build (a plain resolve could pick a multi-GB CUDA build)
	$(PY) -m pip install --quiet -c constraints.txt torch
	$(PY) -m pip install --quiet -c constraints.txt -e '.[test]'
	touch $(STAMP)

venv: $(STAMP)

test: $(STAMP)
	OMP_NUM_THREADS=1 MUJOCO_GL=egl $(PY) -m pytest -q tests

demo: $(STAMP)
	OMP_NUM_THREADS=2 MUJOCO_GL=egl $(VENV)/bin/scp-wbc demo

bench: $(STAMP)
	for b in sim controller mapping dmp policy demos loop; do MUJOCO_GL=egl $(VENV)/bin/scp-wbc bench $$b; done

clean-venv:
	rm -rf $(VENV)
