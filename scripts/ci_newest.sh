#!/usr/bin/env bash
# CI's newest-versions job: a separate virtual environment with the newest versions
# pyproject.toml allows (pip --upgrade --upgrade-strategy eager, no constraints file),
# the versions that differ from constraints/ci.txt listed, then the tests on it: the
# default set, or the pytest arguments given (bash scripts/ci_newest.sh tests/tracking).
# A new release of a dependency that breaks the package fails here, not at a user's.
set -euo pipefail
cd "$(dirname "$0")/.."
venv=$(mktemp -d "${TMPDIR:-/tmp}/stereoloc-newest.XXXXXX")
trap 'rm -rf "$venv"' EXIT

echo "ci_newest: installing the newest allowed versions into $venv ($(date +%T))"
python3 -m venv "$venv"
"$venv/bin/python" -m pip install -q --upgrade pip >/dev/null
"$venv/bin/python" -m pip install -q --upgrade --upgrade-strategy eager -e '.[test]'
"$venv/bin/python" scripts/write_constraints.py --check --subset \
  || echo "ci_newest: (the versions above differ from constraints/ci.txt: the tests below try them)"
echo "ci_newest: tests ($(date +%T))"
"$venv/bin/python" -m pytest -q -n 2 --dist loadfile "$@"
