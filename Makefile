# Two commands for a new user: `make demo` and `make test`.
PY      ?= python3
VENV    ?= .venv
BIN     := $(VENV)/bin
STAMP   := $(VENV)/.installed

.PHONY: demo test fuzz lint bench venv clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e ".[dev]"
	touch $(STAMP)

venv: $(STAMP)

demo: $(STAMP)
	$(BIN)/dvs serve --scenario paper-fig2-saddle

test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/mypy
	$(BIN)/python -m pytest -q -n 2 --dist loadfile

# The REST fuzz run and the load test alone, with their figures (both are also part of `make test`).
fuzz: $(STAMP)
	$(BIN)/python -m pytest -q -s tests/app/test_fuzz.py tests/app/test_load.py

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/mypy

bench: $(STAMP)
	$(BIN)/dvs bench all

clean:
	rm -rf $(VENV) runs artifacts .pytest_cache .ruff_cache .mypy_cache
