#!/usr/bin/env bash
# The mission with each estimator on the same generated tables (every support kind): one
# `slp survey --gen` per estimator (the same seed generates the same tables), its table and
# summary printed, its runs kept under OUTDIR/ESTIMATOR.
#
#   scripts/estimator-mission-survey.sh OUTDIR [SEED] [COUNT] [BOXES] [ESTIMATORS]
#   scripts/estimator-mission-survey.sh /tmp/ms 11 12 1..3 "rls friction"
#
# SLP (default target/release/slp) is the binary; JOBS (default 2) the runs at once.
set -euo pipefail
out=${1:?usage: $0 OUTDIR [SEED] [COUNT] [BOXES] [ESTIMATORS]}
seed=${2:-11}
count=${3:-12}
boxes=${4:-1..3}
estimators=${5:-rls friction}
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
slp=${SLP:-$root/target/release/slp}
jobs=${JOBS:-2}
[[ -x "$slp" ]] || { echo "no slp binary at $slp (cargo build --release, or SLP=...)" >&2; exit 2; }

for e in $estimators; do
    echo "== estimator $e"
    "$slp" survey --gen --seed "$seed" --count "$count" --boxes "$boxes" \
        --supports uniform,corners,ring,random --estimator "$e" --jobs "$jobs" --out "$out/$e"
done
