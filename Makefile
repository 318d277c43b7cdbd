# The two set-up commands of the README: `make demo` and `make test`.
# Each creates the virtual environment and installs the project on first use.
VENV ?= .venv
PY := $(VENV)/bin/python
PIP := $(PY) -m pip

.PHONY: demo test lint bench clean

$(VENV)/.installed: pyproject.toml
	python3 -m venv $(VENV)
	$(PIP) install -q --upgrade pip
	# torch first and pinned: the CPU build on this disk; stable-baselines3 would pull a CUDA one
	$(PIP) install -q "torch==2.13.0"
	$(PIP) install -q -e ".[server,rl,test,camera]"
	touch $@

demo: $(VENV)/.installed
	$(VENV)/bin/rlsar demo --out out/demo

test: $(VENV)/.installed
	$(PY) -m pytest -q

lint: $(VENV)/.installed
	$(PY) -m ruff check src tests benchmarks tools

bench: $(VENV)/.installed
	$(PY) benchmarks/run_all.py out/bench

clean:
	rm -rf $(VENV) out
