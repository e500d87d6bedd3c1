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

.PHONY: demo test install lint bench clean $(TEST_PYTHONS:%=pytest-%)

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

# The suites on the Pythons run side by side, one make job each (a pytest run keeps about one
# core busy); --output-sync prints each run's output whole when it ends, and -k lets the other
# run finish when one fails, so both summary lines are shown and make exits non-zero. The venvs
# are made first, one after the other (editable installs write the shared bimloc.egg-info), and
# the Fuseki jar is fetched once before the runs instead of by both at once (on a machine where
# it cannot be had the Fuseki tests say so themselves).
test: lint $(TEST_PYTHONS:%=.venv-%/.installed)
	-@$(LINT_VENV)/bin/python -c 'from bimloc.query.fuseki import fuseki_jar, missing_tools; missing_tools() or fuseki_jar()'
	@$(MAKE) --no-print-directory -k -j$(words $(TEST_PYTHONS)) --output-sync=target $(TEST_PYTHONS:%=pytest-%)

$(TEST_PYTHONS:%=pytest-%): pytest-%: .venv-%/.installed
	@echo "== pytest on Python $*"
	.venv-$*/bin/pytest

bench: $(STAMP)
	for b in benchmarks/*.py; do $(BIN)/python $$b || exit 1; done

clean:
	rm -rf $(VENV) .venv-* out .pytest_cache
