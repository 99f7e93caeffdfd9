# armcap: `make demo` runs the pipeline on the bundled sample session, `make test` runs the tests.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
ARMCAP := $(VENV)/bin/armcap
SAMPLE := sample_sessions/s1

.PHONY: demo test lint bench golden sample venv clean

$(VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev]'
	touch $@

venv: $(VENV)/.installed

demo: venv
	$(ARMCAP) info $(SAMPLE)

test: venv lint
	$(ARMCAP) --help > /dev/null
	$(PY) -m pytest -q

lint: venv
	$(PY) -m ruff check armcap_cli tests

bench: venv
	$(PY) -m armcap_cli.bench

golden: venv
	$(PY) -m pytest -q tests/test_golden.py --regen-golden

sample: venv
	$(ARMCAP) synth $(SAMPLE) --seed 1 --frames 96 --variant standard --format jpg --force

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache
