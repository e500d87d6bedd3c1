# The two set-up commands: `make demo` and `make test`. Everything else is a helper.
# `make demo` and the benchmarks run in .venv on PY. `make test` runs the suite on the oldest and
# the newest supported Python (TEST_PYTHONS), each in a venv of its own, so both ends of the
# supported range are what CI proves; `make test TEST_PYTHONS=3.11` is the quick local run.
PY ?= $(or $(call python_for,3.11),python3.11)
TEST_PYTHONS ?= 3.10 3.13
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
LINT_VENV := .venv-$(lastword $(TEST_PYTHONS))

# The interpreter for version $(1): pyenv's build if there is one, else python$(1) on PATH
# (pyenv's shims on PATH answer only for the selected version, so they come second).
python_for = $(firstword $(wildcard $(shell pyenv root 2>/dev/null)/versions/$(1).*/bin/python$(1)) $(shell command -v python$(1)))

# $(1): interpreter, $(2): venv folder.
define install_venv
	$(1) -m venv $(2)
	$(2)/bin/pip install -q --upgrade pip
	$(2)/bin/pip install -q -c requirements.lock -e '.[test]'
	touch $(2)/.installed
endef

.PHONY: demo test install lint bench clean

$(STAMP): pyproject.toml requirements.lock
	@command -v $(PY) >/dev/null || { echo "make: error: no Python 3.11 ($(PY)); pass PY=/path/to/python3.10..3.13" >&2; exit 2; }
	$(call install_venv,$(PY),$(VENV))

.venv-%/.installed: pyproject.toml requirements.lock
	@test -n "$(call python_for,$*)" || { echo "make: error: no Python $* (neither pyenv's nor python$* on PATH)" >&2; exit 2; }
	$(call install_venv,$(call python_for,$*),.venv-$*)

install: $(STAMP)

demo: $(STAMP)
	$(BIN)/bimloc demo --out out/demo

lint: $(LINT_VENV)/.installed
	$(LINT_VENV)/bin/ruff check .
	$(LINT_VENV)/bin/python tests/layers.py

test: lint $(TEST_PYTHONS:%=.venv-%/.installed)
	for v in $(TEST_PYTHONS); do echo "== pytest on Python $$v"; .venv-$$v/bin/pytest || exit 1; done

bench: $(STAMP)
	for b in benchmarks/*.py; do $(BIN)/python $$b || exit 1; done

clean:
	rm -rf $(VENV) .venv-* out .pytest_cache
