# Two commands on a fresh machine: `make run` and `make test`.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
# The whole project for development: every extra and the test tools.
STAMP := $(VENV)/.installed
# Enough for the game: the core and the [game] extra.
GAME_STAMP := $(VENV)/.installed-game

.PHONY: run run-proxied test lint format typecheck clean

$(BIN)/python:
	$(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

$(STAMP): pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet -e '.[all,test]'
	touch $(STAMP) $(GAME_STAMP)

$(GAME_STAMP): pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet -e '.[game]'
	touch $(GAME_STAMP)

run: $(GAME_STAMP)
	$(BIN)/clp serve

# The game on http://127.0.0.1:8000 through HAProxy, in front of INSTANCES clp serve
# (docs/deploy.md); needs Debian's haproxy (apt-get install haproxy).
INSTANCES ?= 2
run-proxied: $(GAME_STAMP)
	$(BIN)/clp deploy run --instances $(INSTANCES)

# The suite includes tests/test_install.py: the wheel in fresh virtual environments.
test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy
	$(BIN)/python -m pytest -q

lint: $(STAMP)
	$(BIN)/ruff check . && $(BIN)/ruff format --check . && $(BIN)/mypy

format: $(STAMP)
	$(BIN)/ruff format . && $(BIN)/ruff check --fix .

typecheck: $(STAMP)
	$(BIN)/mypy

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache .mypy_cache dist build
