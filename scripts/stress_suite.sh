#!/usr/bin/env bash
# The whole test suite N times in a row while stress-ng keeps every core busy (LOAD % of the time): a test that leans on
# the machine's speed (a wall-clock bound, a sleep instead of a barrier) fails here first.
#
#   scripts/stress_suite.sh [N] [WORKERS] [LOAD]   # defaults: 10 runs, 4 pytest-xdist workers, 100
#
# LOAD is the percentage of each core that stress-ng keeps busy (its --cpu-load): 100 leaves the
# suite about a third of the machine beside 4 workers, 50 about two thirds.
#
# Needs stress-ng (Debian: apt-get install stress-ng) and the test extra (pytest-xdist). Logs go to
# $MAPGPT_STRESS_LOGS (default .stress/): run<i>.log per run and summary.txt, one line a run. Stops
# at the first failing run. The real-server tests run when $MAPGPT_LLAMA_URL names a server.
set -euo pipefail
cd "$(dirname "$0")/.."
runs="${1:-10}"
workers="${2:-4}"
load="${3:-100}"
logs="${MAPGPT_STRESS_LOGS:-.stress}"
command -v stress-ng >/dev/null || { echo "stress-ng is not installed (apt-get install stress-ng)" >&2; exit 2; }
mkdir -p "$logs"
stress-ng --cpu "$(nproc)" --cpu-load "$load" --timeout 12h --quiet &
stress_pid=$!
trap 'kill "$stress_pid" 2>/dev/null || true' EXIT
for i in $(seq 1 "$runs"); do
  start=$(date +%s)
  status=0
  # One file per worker, in collection order (tests/conftest.py puts the minutes-long real-server
  # tests first), not largest file first: they then run beside the rest instead of after it.
  python -m pytest -p no:cacheprovider -n "$workers" --dist loadfile --no-loadscope-reorder \
    >"$logs/run$i.log" 2>&1 || status=$?
  result=$(grep -E '[0-9]+ (passed|failed)' "$logs/run$i.log" | tail -1)
  echo "run $i (stress-ng --cpu $(nproc) --cpu-load $load, $workers workers): exit $status, $(( $(date +%s) - start )) s, load $(cut -d' ' -f1 /proc/loadavg): $result" | tee -a "$logs/summary.txt"
  [ "$status" = 0 ] || exit "$status"
done
