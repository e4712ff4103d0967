#!/bin/sh
# reports/latest as the README's main command writes it on a fresh machine: a fresh clone of this
# checkout's HEAD, the Quick start's main command run there and timed (install, bench, report, select of
# the `quick` suite; `tools/quickstart.py` records it in quickstart.json), the pytest-benchmark timing
# suite's timing.json in the clone's environment, the report again (it renders timing.json), then every
# generated sentence of the README and the docs rewritten from the stores (`python tools/docs_tables.py`).
# Run from the repository root, with everything committed (the clone measures HEAD), in the environment
# the Quick start installs, on a quiet machine:
#
#     sh tools/regenerate_latest.sh [NEW_DIR]      # default out/latest-regen (must not exist)
#
# NEW_DIR/clone is the clone; its store (NEW_DIR/clone/out/quick) is copied to reports/latest.
# docs/report.md describes it; tests/project/test_claims.py checks that reports/latest is this command's output.
set -eu
out=${1:-out/latest-regen}
if [ -e "$out" ]; then
    echo "$out: expected a new directory, got an existing path (a store there would be resumed)" >&2
    exit 2
fi
if [ -n "$(git status --porcelain --untracked-files=no)" ]; then
    echo "uncommitted changes: the fresh clone measures HEAD ($(git rev-parse --short HEAD)); commit them first" >&2
    exit 2
fi
mkdir -p "$out"
clone="$out/clone"
git clone -q . "$clone"
python tools/quickstart.py "$clone"
store="$clone/out/quick"
(
    cd "$clone"
    unset PYTHONPATH VIRTUAL_ENV
    . .venv/bin/activate
    python -m pytest benchmarks --benchmark-json out/quick/timing.json
    mpcbench report out/quick
)
rm -rf reports/latest
cp -r "$store" reports/latest
python tools/docs_tables.py
echo "reports/latest: regenerated from $store; review git diff README.md docs/ reports/latest"
