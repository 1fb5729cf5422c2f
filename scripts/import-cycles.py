#!/usr/bin/env python3
"""Import cycles between the files of each crate.

A file depends on the files of the modules its `crate::...` and `super::...` paths name
(comments and everything from the first `#[cfg(test)]` on are skipped; a parent's `mod child;`
declaration is not a dependency). Prints every strongly connected set of files and exits 1 if
there is one. On the tree before the layering it finds the four cycles that were there
(ipc/events <-> ipc/ports, faults <-> nodes/perception, cli_bench <-> cli_bench_e2e, and
planner's problem -> hinged -> geometry -> problem).

It also checks the application's layer rule: no file under `src/runtime/` names `crate::cli`.

Usage: scripts/import-cycles.py [CRATE_SRC_DIR...] (default: every crate of the workspace)"""
import os, re, sys

def module_files(src):
    """module path (tuple) -> file, for every .rs file under src."""
    out = {}
    for dirpath, _, files in os.walk(src):
        for f in files:
            if not f.endswith('.rs'):
                continue
            rel = os.path.relpath(os.path.join(dirpath, f), src)[:-3].split(os.sep)
            if rel[-1] in ('lib', 'main', 'mod'):
                rel = rel[:-1]
            out[tuple(rel)] = os.path.join(dirpath, f)
    return out

def strip(text):
    text = re.sub(r'//[^\n]*', '', text)
    i = text.find('#[cfg(test)]')
    return text if i < 0 else text[:i]

def deps(path, mod, mods):
    text = strip(open(path).read())
    found = set()
    for m in re.finditer(r'\b(crate|super)((?:::\w+)+)', text):
        parts = m.group(2).split('::')[1:]
        base = list(mod) if m.group(1) == 'super' else []
        if m.group(1) == 'super':
            # `super` of a mod.rs/lib.rs module is its parent; of a file, the file's parent module.
            base = base[:-1]
        full = base + parts
        while full and tuple(full) not in mods:
            full = full[:-1]
        target = mods.get(tuple(full))
        if target and target != path:
            found.add(target)
    # `use super::{a, b}` lists: each name may be a module
    for m in re.finditer(r'\b(crate|super)::\{([^}]*)\}', text):
        base = [] if m.group(1) == 'crate' else list(mod)[:-1]
        for name in re.findall(r'\b(\w+)', m.group(2)):
            t = mods.get(tuple(base + [name]))
            if t and t != path:
                found.add(t)
    return found

def cycles(src):
    mods = module_files(src)
    graph = {f: deps(f, m, mods) for m, f in mods.items()}
    index, low, stack, on, out, n = {}, {}, [], set(), [], [0]
    def visit(v):
        index[v] = low[v] = n[0]; n[0] += 1; stack.append(v); on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w); low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop(); on.discard(w); comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))
    sys.setrecursionlimit(10000)
    for v in graph:
        if v not in index:
            visit(v)
    return out

dirs = sys.argv[1:] or ['src', 'hal/src', 'control/src', 'perception/src', 'planner/src', 'sim_backend/src']
bad = 0
for d in dirs:
    for c in cycles(d):
        bad += 1
        print(f'{d}: cycle between ' + ', '.join(c))
print(f'{bad} import cycle(s)')
layer = 0
for dirpath, _, files in os.walk('src/runtime'):
    for f in files:
        p = os.path.join(dirpath, f)
        if f.endswith('.rs') and re.search(r'\bcrate::cli\b', strip(open(p).read())):
            layer += 1
            print(f'{p}: the runtime uses the CLI (crate::cli)')
sys.exit(1 if bad or layer else 0)
