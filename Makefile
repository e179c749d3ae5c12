# `make run` (local service with demo airspace), `make test` (the whole suite) and `make check` (the fast tier).
PYTHON ?= $(shell command -v python3.11 || command -v python3)
HOST ?= 127.0.0.1
PORT ?= 8000
AIRSPACE ?= scenarios/demo-city.geojson
export DATABASE_URL ?= postgresql://postgres@127.0.0.1:5432/uam
INTEROP_URL ?= http://$(HOST):$(PORT)

.PHONY: run test check lint openapi db deps sysdeps migrate report clean interop interop-venv

sysdeps:  ## Debian packages the suite needs (PostGIS, Chromium + ChromeDriver, ...), when missing; the interop venv
	@bash scripts/install_system_packages.sh >/dev/null

interop-venv:  ## Python 3.13 venv with InterUSS's interuss-monitoring (pinned in tests/interop/; rebuilt only when the pin changes)
	@bash scripts/interop_venv.sh >/dev/null

interop: interop-venv  ## InterUSS's own client against a running service (`make run`; INTEROP_URL=...): step, expected, actual
	@"$$(bash scripts/interop_venv.sh | tail -n 1)" tests/interop/driver.py --base-url "$(INTEROP_URL)" --table

DEPS_STAMP := .cache/deps-$(notdir $(PYTHON)).stamp

deps: $(DEPS_STAMP)  ## install the Python package (editable, with dev tools) when pyproject.toml changed

$(DEPS_STAMP): pyproject.toml
	PIP_BREAK_SYSTEM_PACKAGES=1 $(PYTHON) -m pip install -q -e '.[dev]'
	@mkdir -p $(dir $@) && touch $@

db:  ## local PostgreSQL + PostGIS (installs the Debian packages when missing)
	@bash scripts/setup_postgis.sh

migrate: deps db
	$(PYTHON) -m app migrate

run: migrate  ## migrations, demo airspace, API + worker in the foreground (Ctrl-C stops both)
	@bash scripts/run_local.sh "$(PYTHON)" "$(HOST)" "$(PORT)" "$(AIRSPACE)"

lint: deps
	$(PYTHON) -m ruff check .
	lint-imports
	$(PYTHON) -m mypy

test: sysdeps lint db  ## Debian packages, ruff, import contracts, mypy, then pytest against a real PostGIS (throwaway database)
	$(PYTHON) -m pytest

check: lint  ## the fast tier: ruff, import contracts, mypy, then the tests that need neither PostGIS nor BlueSky
	$(PYTHON) -m pytest -m "not db and not bluesky"

openapi: deps  ## regenerate openapi/openapi.json from the app
	$(PYTHON) -m app openapi --output openapi/openapi.json

report: deps db  ## benchmarks/results/REPORT.md: paper tables beside ours, congested run, scaling, figures
	$(PYTHON) benchmarks/report.py
