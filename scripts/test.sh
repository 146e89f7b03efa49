#!/usr/bin/env bash
# The project's test command: install into .venv (pinned), then lint, type-check, test.
# Usage: bash scripts/test.sh [extra pytest args]
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
    "$PY" -m venv .venv
fi
.venv/bin/python -m pip install --quiet --disable-pip-version-check -c constraints.txt -e ".[dev]"
echo "== ruff"
.venv/bin/ruff check src tests benchmarks examples
.venv/bin/ruff format --check src tests benchmarks examples
echo "== mypy (strict, src/flexfollow)"
.venv/bin/mypy
echo "== pytest"
.venv/bin/python -m pytest -q "$@"
