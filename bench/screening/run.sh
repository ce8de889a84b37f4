#!/bin/bash
# Issue 24's decoder screening, one run at a time (2 threads; the pod config sets 1 itself):
#   bench/screening/run.sh [NAME ...]      (default: screen-pod pod-floor screen-conv-win screen-cpu)
# Models and logs go to results/screen/; rerunning resumes (or skips) finished runs.
set -u
cd "$(dirname "$0")/../.."
export PYTHONPATH=$PWD OMP_NUM_THREADS=2
PY=.venv/bin/python
mkdir -p results/screen
for c in ${@:-screen-pod pod-floor screen-conv-win screen-cpu}; do
  echo "$(date -u +%T) start $c"
  if [ "$c" = pod-floor ]; then
    [ -s results/screen/pod_floor.txt ] || $PY -m bench.decoder_screening --pod-floor data/paper --modes 400 \
      > results/screen/pod_floor.txt 2>&1
  else
    $PY -m orchestration.cli train --data data/paper --config bench/screening/$c.json \
      --out results/screen/$c --quiet > results/screen/$c.log 2>&1
  fi
  echo "$(date -u +%T) end $c rc=$?"
done
