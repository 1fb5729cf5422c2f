#!/usr/bin/env bash
# Box identification side by side, slp and the paper's pipeline in OpenCV, on the same generated
# frames: renders FRAMES frames (default 48) of varied scenes with the simulator's camera into
# DIR (default target/identify-frames) with their truth, prints slp's table, then OpenCV's.
#
#   scripts/opencv-identify-bench.sh [DIR] [FRAMES] [SEED] [ROUNDS]
#
# The Python side runs in a venv under target/opencv-bench-venv; opencv-python-headless and
# numpy are installed there from PyPI when missing. CARGO_TARGET_DIR is honoured.
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
target=${CARGO_TARGET_DIR:-$root/target}
dir=${1:-$target/identify-frames}
frames=${2:-48}
seed=${3:-1}
rounds=${4:-10}
venv=$target/opencv-bench-venv

cd "$root"
cargo build --release -p slp-perception --example identify_frames
example=$target/release/examples/identify_frames
"$example" render "$dir" "$frames" "$seed"
echo
"$example" bench "$dir" "$rounds"
echo

if ! "$venv/bin/python" -c "import cv2, numpy" 2>/dev/null; then
    python3 -m venv "$venv"
    "$venv/bin/pip" install --quiet opencv-python-headless numpy
fi
"$venv/bin/python" "$root/scripts/opencv-identify-bench.py" "$dir" "$rounds"
