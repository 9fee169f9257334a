# Two commands on a fresh machine: `make demo` and `make test`.
# `make demo FIRMWARE=sitl` (or sitl:PATH) runs the demo against real ArduCopter SITL (docs/sitl.md).
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin

.PHONY: install test demo lint bench clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)

$(VENV)/.installed: pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $@

install: $(VENV)/.installed

test: install
	$(BIN)/python -m pytest -q

demo: install
	$(BIN)/benchtool demo $(if $(FIRMWARE),--firmware $(FIRMWARE))

lint: install
	$(BIN)/ruff check benchtool tests benchmarks

bench: install
	$(BIN)/python benchmarks/run_all.py

clean:
	rm -rf $(VENV) build *.egg-info demo-out
