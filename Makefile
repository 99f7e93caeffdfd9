# armcap: `make demo` runs the pipeline on the bundled sample session, `make test` runs the tests.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
ARMCAP := $(VENV)/bin/armcap
SAMPLE := sample_sessions/s1

.PHONY: demo test test-slow lint bench golden sample venv clean

$(VENV)/.installed: pyproject.toml constraints.txt
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -c constraints.txt -e '.[dev]'
	touch $@

venv: $(VENV)/.installed

demo: venv
	$(PY) -m pip install --quiet -c constraints.txt -e '.[plots]'
	$(ARMCAP) info $(SAMPLE)
	$(ARMCAP) track $(SAMPLE) --evaluate
	$(ARMCAP) render-overlay $(SAMPLE) --camera both
	$(ARMCAP) plot $(SAMPLE) --frames 10,40
	$(ARMCAP) export $(SAMPLE) --format bvh
	@echo "demo outputs (overlay video, plots, BVH):"
	@ls -1 $(SAMPLE)/armcap/overlay_both.* $(SAMPLE)/armcap/plots/*.png \
		$(SAMPLE)/armcap/export/arm.bvh

test: venv lint
	$(ARMCAP) --help > /dev/null
	$(PY) -m pytest -q

test-slow: venv
	$(PY) -m pytest -q -m slow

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
