# Set-up and the two main jobs. Everything lives in a local virtual environment, .venv/.
PYTHON ?= python3
VENV := .venv
STAMP := $(VENV)/.installed
PROBLEM ?= quad-qc
OUT ?= runs/latest

.PHONY: run test venv clean

venv: $(STAMP)

$(STAMP): requirements.txt setup.py package.xml
	test -x $(VENV)/bin/python || $(PYTHON) -m venv $(VENV)
	$(VENV)/bin/pip install --quiet --upgrade pip
	$(VENV)/bin/pip install --quiet -r requirements.txt
	$(VENV)/bin/pip install --quiet --no-deps --no-build-isolation -e .
	touch $(STAMP)

# A DNN-guided landing with the shipped model, through the simulator, guidance and recorder nodes.
run: $(STAMP)
	$(VENV)/bin/lander run --problem $(PROBLEM) --out $(OUT)

test: $(STAMP)
	$(VENV)/bin/python -m pytest -q -n auto --dist loadfile test

clean:
	rm -rf build install log runs
