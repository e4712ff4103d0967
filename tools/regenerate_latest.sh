#!/bin/sh
# reports/latest as the README's main command writes it (bench, report, select of the `quick` suite, into a
# new directory), plus the pytest-benchmark timing suite's timing.json, then every generated sentence of the
# README and the docs rewritten from the stores (`python tools/docs_tables.py`). Run from the repository
# root, in the environment the Quick start installs, on a quiet machine:
#
#     sh tools/regenerate_latest.sh [NEW_DIR]      # default out/latest-regen (must not exist)
#
# docs/report.md describes it; tests/project/test_claims.py checks that reports/latest is this command's output.
set -eu
out=${1:-out/latest-regen}
if [ -e "$out" ]; then
    echo "$out: expected a new directory, got an existing path (a store there would be resumed)" >&2
    exit 2
fi
mpcbench bench --suite quick --out "$out"
python -m pytest benchmarks --benchmark-json "$out/timing.json"
mpcbench report "$out"
mpcbench select "$out"
rm -rf reports/latest
cp -r "$out" reports/latest
python tools/docs_tables.py
echo "reports/latest: regenerated from $out; review git diff README.md docs/ reports/latest"
