#!/usr/bin/env bash
# Regenerate environment.lock (exact pins, transitive ones included) from pyproject.toml.
# Usage: make lock   (or: bash scripts/lock.sh)
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
"$PY" -m pip install --quiet "pip-tools>=7.4"
constraints=$(mktemp)
trap 'rm -f "$constraints"' EXIT
echo "torch==2.13.0" > "$constraints"   # the CPU build: keep in step with pyproject's torch range
"$PY" -m piptools compile --quiet --extra book --extra test --strip-extras \
  --no-emit-find-links --no-emit-index-url --no-emit-trusted-host \
  -c "$constraints" -o environment.lock pyproject.toml
# A local build label (e.g. +cpu) exists on no public index: keep the plain pin.
sed -i -E 's/^(torch==[0-9.]+)\+[a-z0-9]+/\1/; s#-c /tmp/[^ ]*#-c <torch pin>#; s#--constraint=/tmp/[^ ]*#--constraint=<torch pin>#' environment.lock
echo "environment.lock refreshed: $(grep -c '==' environment.lock) pins"
