#!/usr/bin/env bash
# The mission with each estimator on the same generated tables: `slp gen` scenarios (every
# support kind), `slp run --estimator E --json` on each, two at a time, one process per run;
# then per estimator the successes, the failures' reasons, and the median and 90th percentile of
# pushes and replans per box.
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

mkdir -p "$out"
"$slp" gen --count "$count" --boxes "$boxes" --seed "$seed" \
    --supports uniform,corners,ring,random --out "$out/scenarios" >/dev/null
for f in "$out"/scenarios/*.toml; do
    for e in $estimators; do
        echo "$f $e"
    done
done | xargs -P "$jobs" -n 2 sh -c '
    name=$(basename "$0" .toml)
    "'"$slp"'" run --scenario "$0" --estimator "$1" --json --no-report \
        >"'"$out"'/$name.$1.json" 2>"'"$out"'/$name.$1.err" || true'

python3 - "$out" $estimators <<'EOF'
import glob, json, os, sys

out, estimators = sys.argv[1], sys.argv[2:]

def pct(v, p):
    s = sorted(v)
    return s[min(max(int(-(-len(s) * p // 1)), 1), len(s)) - 1] if s else float("nan")

print(f"{'estimator':<10} {'solved':>8}  pushes/box p50 p90  replans/push p50 p90  failures")
for e in estimators:
    runs, ok, per_box, per_push, fails = 0, 0, [], [], {}
    for path in sorted(glob.glob(os.path.join(out, f"*.{e}.json"))):
        runs += 1
        try:
            r = json.load(open(path))
        except (ValueError, OSError):
            fails["no report"] = fails.get("no report", 0) + 1
            continue
        if r["success"]:
            ok += 1
            per_box.append(r["pushes"] / len(r["boxes"]))
            per_push.append(r["replans"] / max(r["pushes"], 1))
        else:
            why = r["stop"]["reason"] if isinstance(r["stop"], dict) else str(r["stop"])
            fails[why] = fails.get(why, 0) + 1
    print(
        f"{e:<10} {ok:>3}/{runs:<4}  {pct(per_box, 0.5):14.1f} {pct(per_box, 0.9):4.1f}"
        f"  {pct(per_push, 0.5):16.2f} {pct(per_push, 0.9):4.2f}  {fails or '-'}"
    )
EOF
