#!/usr/bin/env python3
"""The learner's survey: boxes drawn wider than the built-ins, pushed in the simulator through
the whole stack (`slp learn`, camera and force estimate included), their push logs refitted by
every estimator (`slp learn --from`), and the prediction errors from each box's third push on
tabled per estimator and per support kind (median and 90th percentile).

    python3 scripts/learn-survey.py --boxes 24 --pushes 8 --seed 1 --out /tmp/learn-survey
    python3 scripts/learn-survey.py --logs /work/data/mujoco-logs/boxes.jsonl \
        --truth /work/data/mujoco-logs/truth.json   # another engine's logs, refitted only

The simulator's boxes are written as one-box scenario files (sizes 5-13 cm, heights 3-7 cm,
frictions 0.15-0.8, masses 0.15-0.8 kg, the support kinds of --supports in turn); their logs are
joined into `all.jsonl` with box ids renumbered. Nothing here reads the learner's internals.
"""

import argparse
import json
import os
import random
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor

ESTIMATORS = ["paper", "rls", "rls-shift", "rls-friction"]
SCORED_FROM = 3

SCENARIO = """name = "{name}"
seed = {seed}

[table]
center = [0.45, 0.0]
size = [0.50, 0.70]

[[box]]
size = [{l:.4f}, {b:.4f}, {h:.4f}]
mass = {mass:.3f}
friction = {mu:.3f}
start = [{x:.4f}, {y:.4f}, {th:.4f}]
goal = [{x:.4f}, {y:.4f}, {th:.4f}]
{support}"""


def fail(msg):
    print(f"learn-survey: {msg}", file=sys.stderr)
    sys.exit(2)


def draw_boxes(n, seed, supports):
    rng = random.Random(seed)
    boxes = []
    for k in range(n):
        boxes.append(
            {
                "l": rng.uniform(0.05, 0.13),
                "b": rng.uniform(0.05, 0.13),
                "h": rng.uniform(0.03, 0.07),
                "mu": rng.uniform(0.15, 0.8),
                "mass": rng.uniform(0.15, 0.8),
                "x": rng.uniform(0.42, 0.48),
                "y": rng.uniform(-0.08, 0.08),
                "th": rng.uniform(-3.14159, 3.14159),
                "kind": supports[k % len(supports)],
            }
        )
    return boxes


def support_line(kind, k, seed):
    if kind == "uniform":
        return ""
    if kind == "random":
        return f'support = "random:{seed * 1000 + k}"\n'
    return f'support = "{kind}"\n'


def run_box(slp, out, k, box, pushes, seed):
    d = os.path.join(out, f"box-{k:02d}")
    os.makedirs(d, exist_ok=True)
    path = os.path.join(d, "scenario.toml")
    with open(path, "w") as f:
        f.write(
            SCENARIO.format(
                name=f"survey-{seed}-{k}",
                seed=seed * 1000 + k,
                support=support_line(box["kind"], k, seed),
                **{key: v for key, v in box.items() if key != "kind"},
            )
        )
    cmd = [slp, "learn", "--scenario", path, "--pushes", str(pushes), "--json", "--report", d]
    p = subprocess.run(cmd, capture_output=True, text=True)
    log = os.path.join(d, "pushes.jsonl")
    if not os.path.exists(log):
        return k, None, f"exit {p.returncode}: {p.stderr.strip()[-300:]}"
    return k, log, None if p.returncode == 0 else f"exit {p.returncode} (stopped early)"


def join_logs(logs, out_path):
    """One log of many, each file's boxes renumbered in turn; returns new id -> (file, old id)."""
    ids = {}
    with open(out_path, "w") as out:
        for name, log in logs:
            local = {}
            with open(log) as f:
                for line in f:
                    if not line.strip():
                        continue
                    push = json.loads(line)
                    old = push["box"]
                    if old not in local:
                        local[old] = len(ids)
                        ids[local[old]] = (name, old)
                    push["box"] = local[old]
                    out.write(json.dumps(push) + "\n")
    return ids


def percentile(v, p):
    s = sorted(v)
    if not s:
        return float("nan")
    i = min(max(int(-(-len(s) * p // 1)), 1), len(s)) - 1
    return s[i]


def fit(slp, log, estimator):
    p = subprocess.run(
        [slp, "learn", "--from", log, "--estimator", estimator, "--json"],
        capture_output=True,
        text=True,
    )
    if p.returncode != 0:
        return None, p.stderr.strip()
    return json.loads(p.stdout), None


def table(slp, log, kind_of, estimators):
    rows = []
    for e in estimators:
        r, err = fit(slp, log, e)
        if r is None:
            rows.append((e, "-", 0, err))
            continue
        groups = {}
        for p in r["pushes"]:
            if p["push"] < SCORED_FROM:
                continue
            for g in ("all", kind_of.get(p["box"], "?")):
                groups.setdefault(g, []).append(p)
        for g in sorted(groups, key=lambda g: (g != "all", g)):
            ps = groups[g]
            mm = [p["error_m"] * 1e3 for p in ps]
            deg = [p["error_rad"] * 57.29578 for p in ps]
            rows.append(
                (
                    e,
                    g,
                    len(ps),
                    f"{percentile(mm, 0.5):6.2f} {percentile(mm, 0.9):6.2f} {max(mm):6.1f}"
                    f" | {percentile(deg, 0.5):6.2f} {percentile(deg, 0.9):6.2f} {max(deg):6.1f}",
                )
            )
    print(f"{'estimator':<13} {'support':<11} {'n':>4}   mm: median    p90    max |  deg: median    p90    max")
    for e, g, n, s in rows:
        print(f"{e:<13} {g:<11} {n:>4}   {s}")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--boxes", type=int, default=24)
    ap.add_argument("--pushes", type=int, default=8)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--out", default="/tmp/learn-survey")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--slp", default=os.path.join(os.path.dirname(__file__), "..", "target", "release", "slp"))
    ap.add_argument("--supports", default="uniform,corners,ring,random")
    ap.add_argument("--estimators", default=",".join(ESTIMATORS))
    ap.add_argument("--logs", help="refit this push log instead of running the simulator")
    ap.add_argument(
        "--truth",
        help="with --logs: a truth.json naming each box's support `kind` (tools/mujoco-pushes' or this survey's)",
    )
    a = ap.parse_args()
    if not os.path.exists(a.slp):
        fail(f"{a.slp}: no slp binary (cargo build --release, or --slp PATH)")
    if a.boxes < 1 or a.pushes < SCORED_FROM or a.jobs < 1:
        fail("--boxes and --jobs must be >= 1 and --pushes >= 3")
    estimators = [e for e in a.estimators.split(",") if e]
    if a.logs:
        kind_of = {}
        if a.truth:
            with open(a.truth) as f:
                t = json.load(f)
            for b in t.get("boxes", []):
                kind_of[b["box"]] = b["kind"]
        table(a.slp, a.logs, kind_of, estimators)
        return
    supports = [s for s in a.supports.split(",") if s]
    os.makedirs(a.out, exist_ok=True)
    boxes = draw_boxes(a.boxes, a.seed, supports)
    with ThreadPoolExecutor(a.jobs) as pool:
        done = list(pool.map(lambda kb: run_box(a.slp, a.out, kb[0], kb[1], a.pushes, a.seed), enumerate(boxes)))
    logs = []
    for k, log, why in done:
        if why:
            print(f"box {k} ({boxes[k]['kind']}): {why}", file=sys.stderr)
        if log:
            logs.append((k, log))
    joined = os.path.join(a.out, "all.jsonl")
    ids = join_logs(logs, joined)
    kind_of = {new: boxes[k]["kind"] for new, (k, _) in ids.items()}
    with open(os.path.join(a.out, "boxes.json"), "w") as f:
        json.dump(boxes, f, indent=1)
    # The joined log's ids with their kinds, in the shape of tools/mujoco-pushes' truth.json
    # (for `--logs all.jsonl --truth truth.json` later).
    with open(os.path.join(a.out, "truth.json"), "w") as f:
        json.dump({"boxes": [{"box": i, "kind": kind_of[i]} for i in sorted(kind_of)]}, f)
    print(f"{len(logs)} of {a.boxes} boxes logged; joined log {joined}")
    table(a.slp, joined, kind_of, estimators)


if __name__ == "__main__":
    main()
