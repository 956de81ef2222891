# hydro rig: two commands set everything up on a fresh machine.
#   make demo   SIL pendulum demo (proposed servo), prints the summary and the paths it wrote
#   make test   lint + the whole test suite
# Both create or refresh .venv/ from requirements.txt and the packages under src/ when needed.

PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.hydro-installed
PKGS   := hydro_model hydro_runtime hydro_plant_sim hydro_servo hydro_pendulum hydro_can_driver hydro_bringup
SETUPS := $(foreach p,$(PKGS),src/$(p)/setup.py src/$(p)/setup.cfg src/$(p)/package.xml)
OUT    ?= runs
# clients written by others that the tests run against hydro's servers (npm, when present)
JS     := test/js
JSSTAMP := $(JS)/node_modules/.hydro-installed

.PHONY: demo test lint bench mutations results docs-data clean venv js

venv: $(STAMP)

$(STAMP): requirements.txt $(SETUPS) Makefile
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --disable-pip-version-check -r requirements.txt
	$(PY) -m pip install --quiet --disable-pip-version-check --no-deps --no-build-isolation --use-pep517 \
		$(foreach p,$(PKGS),-e src/$(p))
	@touch $(STAMP)

js: $(JSSTAMP)

$(JSSTAMP): $(JS)/package.json $(JS)/package-lock.json
	@if command -v npm >/dev/null 2>&1; then \
		npm ci --prefix $(JS) --no-audit --no-fund --silent && touch $@ \
		|| echo "npm ci failed: the tests with Foxglove's JS client will skip"; \
	else echo "npm not found: the tests with Foxglove's JS client will skip"; fi

demo: $(STAMP)
	$(VENV)/bin/hydro sim pendulum --servo proposed --theta0 -16 --out $(OUT)/demo --overwrite

lint: $(STAMP)
	$(VENV)/bin/ruff check src test

# the lockstep and unit tests on both cores (a file's tests on one worker: its module
# fixtures run once), then the real-time graphs one at a time on a machine left to them
test: $(STAMP) lint js
	$(PY) -m pytest -q -n 2 --dist loadfile -m "not realtime" --durations=10 test
	$(PY) -m pytest -q -rs -m "realtime and not mutation" --durations=10 test

# the real-time fault campaign judged: each detector taken out, its fault must fail (~5 min)
mutations: $(STAMP)
	$(PY) -m pytest -q -m mutation -rs test

bench: $(STAMP)
	$(PY) -m hydro_bringup.bench --out $(OUT)/bench

results: $(STAMP)
	$(VENV)/bin/hydro results --out $(OUT)/results

# every run behind docs/data (hours: the soak alone takes an hour), published, then the
# pages' figures rendered from it; `python -m hydro_bringup.docs_data run NAME` makes one
docs-data: $(STAMP)
	$(PY) -m hydro_bringup.docs_data run --out $(OUT)/docs-data

clean:
	rm -rf $(VENV) $(OUT) .pytest_cache $(JS)/node_modules
