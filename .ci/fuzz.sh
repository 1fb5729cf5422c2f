#!/usr/bin/env bash
# Runs every cargo-fuzz target of fuzz/ for a bounded time on the stable toolchain and fails if
# any of them crashes, printing the input that did. The targets: CAN frames (m5_decode), scenario
# files (scenario_parse), image files and camera buffers (image_decode), push logs
# (push_log_parse), robot descriptions (urdf_load), calibration files (calibration_parse) and the
# recordings `slp replay` reads (mcap_read).
#
#   FUZZ_SECONDS   seconds per target (default 60)
#   FUZZ_TARGETS   space-separated subset (default: every target the features build)
#   FUZZ_FEATURES  `recording` builds mcap_read too (it compiles the whole slp crate, rapier and
#                  iceoryx2 included, with coverage: minutes more than the other six together;
#                  .ci/run leaves it out to keep CI within its budget)
#
# Stable is enough: without a sanitizer (`--sanitizer none`) cargo-fuzz passes only -C options
# (the sancov passes) and libfuzzer-sys builds libFuzzer itself with the cc crate (needs a C++
# compiler). Safe Rust needs no AddressSanitizer to catch what matters here: panics, overflow
# (debug assertions are on), out-of-bounds indexing, timeouts and memory blow-ups.
#
# The committed seed corpus (fuzz/corpus/TARGET) is only read: new inputs go to a scratch corpus
# in fuzz/target/fuzz-corpus/TARGET, so a run never dirties the repository. Crash inputs land in
# fuzz/artifacts/TARGET/ (git-ignored); reproduce one with
#   (cd fuzz && cargo fuzz run --sanitizer none TARGET artifacts/TARGET/crash-...)
set -euo pipefail

CARGO_FUZZ_VERSION=0.13.1
FUZZ_SECONDS=${FUZZ_SECONDS:-60}
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$root/fuzz"

if [[ "$(cargo fuzz --version 2>/dev/null || true)" != "cargo-fuzz $CARGO_FUZZ_VERSION" ]]; then
    echo "fuzz: installing cargo-fuzz $CARGO_FUZZ_VERSION"
    cargo install --locked cargo-fuzz --version "$CARGO_FUZZ_VERSION"
fi

features=${FUZZ_FEATURES:-}
all=$(cargo fuzz list)
if [[ "$features" != *recording* ]]; then all=$(grep -vx mcap_read <<<"$all"); fi
targets=${FUZZ_TARGETS:-$all}
echo "fuzz: building ${targets//$'\n'/ }"
cargo fuzz build --sanitizer none ${features:+--features "$features"}

stamp=$(mktemp)
trap 'rm -f "$stamp"' EXIT
failed=()
for t in $targets; do
    work="target/fuzz-corpus/$t"
    mkdir -p "$work" "artifacts/$t"
    log="target/fuzz-$t.log"
    echo "fuzz: $t for ${FUZZ_SECONDS} s (seed corpus corpus/$t: $(ls "corpus/$t" | wc -l) inputs)"
    if cargo fuzz run --sanitizer none ${features:+--features "$features"} "$t" "$work" "corpus/$t" -- \
        -max_total_time="$FUZZ_SECONDS" -timeout=10 -rss_limit_mb=2048 -print_final_stats=1 \
        >"$log" 2>&1; then
        grep -E '^stat::number_of_executed_units|^Done ' "$log" | sed "s/^/fuzz: $t: /" || true
    else
        failed+=("$t")
        echo "fuzz: $t FAILED; the last lines of $root/fuzz/$log:"
        tail -n 40 "$log"
        found=$(find "artifacts/$t" -type f -newer "$stamp")
        if [[ -n "$found" ]]; then
            echo "fuzz: $t: crashing input(s):"
            for f in $found; do echo "  $root/fuzz/$f"; done
        fi
    fi
done

if ((${#failed[@]})); then
    echo "fuzz: FAILED: ${failed[*]}"
    exit 1
fi
echo "fuzz: every target ran ${FUZZ_SECONDS} s without a crash"
