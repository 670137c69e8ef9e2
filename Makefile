# The README's two commands are `make demo` and `make test`; on a fresh machine they are all
# the set-up there is: each creates .venv when missing and installs the suite into it.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
DEMO_OUT := demo-out

.PHONY: demo test bench lint fixtures clean

$(STAMP): pyproject.toml scripts/system-deps.sh
	scripts/system-deps.sh
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[test,cluster,ros,rerun]'
	# One replay compiles and caches the kernels a replay runs (about 20 s, once), so that
	# the first one a user runs starts warm.
	$(BIN)/stripescan replay fixtures/sessions/fig10 --out $(VENV)/warm-up --no-pictures --quiet
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/stripescan demo --out $(DEMO_OUT)

test: $(STAMP)
	$(BIN)/python -m pytest -q

bench: $(STAMP)
	$(BIN)/python -m benchmarks

lint: $(STAMP)
	$(BIN)/ruff check .

# Re-records the bundled fixture sessions from their scenes (deterministic for the seed).
fixtures: $(STAMP)
	$(BIN)/stripescan simulate fixtures/scenes/fig10.yaml --out fixtures/sessions/fig10 --force
	$(BIN)/stripescan simulate fixtures/scenes/calibration.yaml --out fixtures/sessions/calibration --force

clean:
	rm -rf $(VENV) build $(DEMO_OUT)
