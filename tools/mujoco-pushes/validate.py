#!/usr/bin/env python3
"""Validate a push log against docs/push-log.md (keys, types, clocks, chaining of a box's pushes).

    python3 tools/mujoco-pushes/validate.py /work/data/mujoco-logs/boxes.jsonl
"""

import json
import math
import sys

# `format_version` is slp's extension (README, "push log"): optional, 1 when absent.
TOP = {"format_version", "box", "size", "start", "end", "pusher", "force", "source"}
REQUIRED = {"box", "size", "start", "end", "pusher"}
SIZE = {"length_m", "breadth_m", "height_m"}
POSE = {"x_m", "y_m", "theta_rad"}
PUSHER = {"radius_m", "path"}


def problems(path, chain_tol_m=1e-6, chain_tol_rad=1e-6):
    """Every problem found, as 'line N: field: what' strings."""
    out = []
    last_end = {}
    with open(path) as f:
        for n, line in enumerate(f, 1):
            def bad(field, what):
                out.append(f"line {n}: {field}: {what}")
            try:
                r = json.loads(line)
            except json.JSONDecodeError as e:
                bad("-", f"not JSON ({e})")
                continue
            if not isinstance(r, dict):
                bad("-", "not an object")
                continue
            for k in set(r) - TOP:
                bad(k, "unknown key")
            for k in REQUIRED - set(r):
                bad(k, "missing")
            if REQUIRED - set(r):
                continue
            if r.get("format_version", 1) != 1:
                bad("format_version", f"{r['format_version']!r}, want 1")
            if not isinstance(r["box"], int) or isinstance(r["box"], bool) or r["box"] < 0:
                bad("box", "not a non-negative integer")
            for name, keys in (("size", SIZE), ("start", POSE), ("end", POSE), ("pusher", PUSHER)):
                v = r[name]
                if not isinstance(v, dict) or set(v) != keys:
                    bad(name, f"keys {sorted(v) if isinstance(v, dict) else v!r}, want {sorted(keys)}")
            if any(set(r[k]) != ks for k, ks in (("size", SIZE), ("start", POSE), ("end", POSE), ("pusher", PUSHER))
                   if isinstance(r[k], dict)):
                continue
            for k in SIZE:
                if not (isinstance(r["size"][k], (int, float)) and r["size"][k] > 0):
                    bad(f"size.{k}", "not positive")
            for p in ("start", "end"):
                for k in POSE:
                    if not (isinstance(r[p][k], (int, float)) and math.isfinite(r[p][k])):
                        bad(f"{p}.{k}", "not a finite number")
                th = r[p]["theta_rad"]
                if not (-math.pi < th <= math.pi):
                    bad(f"{p}.theta_rad", f"{th} outside (-pi, pi]")
            if not r["pusher"]["radius_m"] > 0:
                bad("pusher.radius_m", "not positive")
            clocks = [("pusher.path", r["pusher"]["path"])]
            if "force" in r:
                clocks.append(("force", r["force"]))
            for name, s in clocks:
                if not isinstance(s, list) or len(s) < 2:
                    bad(name, "fewer than 2 samples")
                    continue
                if any(not isinstance(x, list) or len(x) != 3 or
                       not all(isinstance(v, (int, float)) and math.isfinite(v) for v in x) for x in s):
                    bad(name, "samples must be [t, a, b] finite numbers")
                    continue
                if s[0][0] != 0:
                    bad(name, f"starts at t = {s[0][0]}, not 0")
                dts = [b[0] - a[0] for a, b in zip(s, s[1:])]
                if min(dts) <= 0:
                    bad(name, "time not strictly increasing")
                if max(dts) > 0.020 + 1e-9:
                    bad(name, f"samples {max(dts)} s apart (at most 0.02)")
            if "force" in r and isinstance(r["force"], list) and \
                    [x[0] for x in r["force"]] != [x[0] for x in r["pusher"]["path"]]:
                bad("force", "not on the path's clock")
            b = r["box"]
            if b in last_end:
                e = last_end[b]
                s0 = r["start"]
                dth = abs(math.remainder(s0["theta_rad"] - e["theta_rad"], 2 * math.pi))
                if math.hypot(s0["x_m"] - e["x_m"], s0["y_m"] - e["y_m"]) > chain_tol_m or dth > chain_tol_rad:
                    bad("start", f"box {b} does not start where its previous push ended")
            last_end[b] = r["end"]
    return out


def main(argv):
    if len(argv) != 2:
        print("usage: validate.py LOG.jsonl", file=sys.stderr)
        return 2
    try:
        found = problems(argv[1])
    except OSError as e:
        print(f"validate.py: cannot read {argv[1]}: {e}", file=sys.stderr)
        return 2
    for p in found[:50]:
        print(p)
    print(f"{argv[1]}: {'OK' if not found else f'{len(found)} problem(s)'}", file=sys.stderr)
    return 0 if not found else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv))
