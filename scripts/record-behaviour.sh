#!/usr/bin/env bash
# record-behaviour.sh BIN OUTDIR: what a structural change must leave unchanged, as JSON files:
# `slp run` on every built-in scenario, `slp learn` (the viscous RLS on box 0, the friction
# estimator on box 2) and `slp bench plan` (three-boxes, hinged-pair). Record before and after
# the change with the two binaries, then scripts/compare-behaviour.py BEFORE AFTER.
set -u
bin=$1; out=$2; mkdir -p "$out"
for s in one-box three-boxes hinged-pair hinged-chain; do
  "$bin" run --json --no-report --scenario $s > "$out/run-$s.json" 2> "$out/run-$s.err"; echo "run $s exit $?" >> "$out/exits"
done
"$bin" learn --json --estimator rls > "$out/learn-rls.json" 2> "$out/learn-rls.err"; echo "learn rls exit $?" >> "$out/exits"
"$bin" learn --json --estimator friction --box 2 > "$out/learn-friction.json" 2> "$out/learn-friction.err"; echo "learn friction exit $?" >> "$out/exits"
"$bin" bench plan --json --seeds 5 > "$out/plan-three.json" 2> "$out/plan-three.err"; echo "plan three exit $?" >> "$out/exits"
"$bin" bench plan --json --seeds 3 --scenario hinged-pair > "$out/plan-hinged.json" 2> "$out/plan-hinged.err"; echo "plan hinged exit $?" >> "$out/exits"
