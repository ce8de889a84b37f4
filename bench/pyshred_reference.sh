#!/usr/bin/env bash
# Issue 24 §2: the PySHRED reference (bench/pyshred_reference.py; docs/journal/2026-12-15-training.md,
# "PySHRED reference"). An optional extra: pyshred needs numpy < 2, so it gets its own venv
# (.venv-pyshred, gitignored; torch pinned to the CPU build first), and the main venv (numpy 2)
# only reads the dataset into plain arrays. Arguments after the script go to the `train` step
# (e.g. --epochs 5 for a smoke run). Needs the finished `make data` and the shipped card.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-python3}
VENV=${PYSHRED_VENV:-.venv-pyshred}
MAIN=${VENV_MAIN:-.venv}
OUT=${OUT:-results/pyshred}
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 PYTHONPATH=$PWD

if [ ! -f "$VENV/.installed" ]; then
  $PY -m venv "$VENV"
  "$VENV/bin/pip" install -q "torch==2.13.0"          # first: the CPU wheel, not a CUDA build
  # pysindy (a pyshred dependency) imports pkg_resources, which setuptools 81 dropped
  "$VENV/bin/pip" install -q "torch==2.13.0" "pyshred==1.1.0" "setuptools<81" pytest
  touch "$VENV/.installed"
fi
test -x "$MAIN/bin/python" || { echo "bench/pyshred_reference.sh: no main venv at $MAIN (run 'make setup')" >&2; exit 2; }
# the shipped model's card (latentgust_contract.card.SHIPPED_MODEL) unless CARD is given
CARD=${CARD:-$("$MAIN/bin/python" -c 'from latentgust_contract.card import SHIPPED_MODEL; print(SHIPPED_MODEL)')/card.json}

if [ ! -f "$OUT/arrays.npz" ] || [ "$CARD" -nt "$OUT/arrays.npz" ] || [ data/paper/index.json -nt "$OUT/arrays.npz" ]; then
  "$MAIN/bin/python" -m bench.pyshred_reference extract --card "$CARD" --data data/paper \
    --out "$OUT/arrays.npz"
fi
"$VENV/bin/python" -m bench.pyshred_reference train --arrays "$OUT/arrays.npz" --out "$OUT" --card "$CARD" "$@"
