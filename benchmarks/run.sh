#!/usr/bin/env bash
# Full benchmark run; output kept in benchmarks/last_run.txt (quoted in the README).
set -euo pipefail
cd "$(dirname "$0")/.."
make -s .venv/.installed
{ date -u; uname -m; nproc; .venv/bin/python benchmarks/bench.py; } | tee benchmarks/last_run.txt
