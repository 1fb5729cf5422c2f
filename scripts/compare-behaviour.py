#!/usr/bin/env python3
"""compare-behaviour.py A B: the JSON files of two record-behaviour.sh directories, equal apart
from wall-clock fields (keys naming wall time, rates, latencies, compute times, overruns).
Prints each file's verdict and its first differences; exits 1 if any file differs."""
import json, sys, os
WALL = ("wall", "_ms", "_us", "elapsed", "per_s", "rate_hz", "period_error", "compute", "overruns", "latency")
def strip(x, path=""):
    if isinstance(x, dict):
        return {k: strip(v, path + "." + k) for k, v in x.items() if not any(w in k for w in WALL)}
    if isinstance(x, list):
        return [strip(v, path) for v in x]
    return x
def diff(a, b, path=""):
    if type(a) != type(b): yield f"{path}: {a!r} != {b!r}"; return
    if isinstance(a, dict):
        for k in sorted(set(a) | set(b)):
            if k not in a or k not in b: yield f"{path}.{k}: only in one"; continue
            yield from diff(a[k], b[k], path + "." + k)
    elif isinstance(a, list):
        if len(a) != len(b): yield f"{path}: len {len(a)} != {len(b)}"
        for i, (x, y) in enumerate(zip(a, b)): yield from diff(x, y, f"{path}[{i}]")
    elif a != b: yield f"{path}: {a!r} != {b!r}"
A, B = sys.argv[1], sys.argv[2]; bad = 0
for f in sorted(os.listdir(A)):
    if not f.endswith(".json"): continue
    try:
        a = strip(json.load(open(os.path.join(A, f)))); b = strip(json.load(open(os.path.join(B, f))))
    except Exception as e:
        print(f"{f}: cannot compare: {e}"); bad += 1; continue
    d = list(diff(a, b))
    print(f"{f}: {'same' if not d else str(len(d)) + ' differences'}"); bad += bool(d)
    for line in d[:10]: print("   ", line)
sys.exit(1 if bad else 0)
