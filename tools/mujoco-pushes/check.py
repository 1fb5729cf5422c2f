#!/usr/bin/env python3
"""Physics self-checks of gen.py against analytic results (run: gen.py --check).

Each check prints its figures and PASS/FAIL; the exit status is 1 if any check fails.
"""

import json
import math
import sys

import mujoco
import numpy as np

import gen


def test_box(kind="uniform", L=0.10, B=0.08, H=0.05, m=0.4, mu=0.4, mu_p=0.3, r=0.010, z=0.0125):
    """A box description like gen.sample_box's, with chosen values."""
    pts, params = gen.support_points(kind, L, B, np.random.default_rng(0))
    return {"kind": kind, "support_params": params, "length_m": L, "breadth_m": B, "height_m": H,
            "mass_kg": m, "com_body_m": [0.0, 0.0, 0.0], "mu_table": mu, "mu_pusher": mu_p,
            "pusher_radius_m": r, "pusher_height_m": z,
            "support_points_body_m": [[float(p[0]), float(p[1])] for p in pts], "support_margin_m": 0.0}


def settled(box, settings, pose=(0.0, 0.0, 0.0)):
    sim = gen.BoxSim(box, settings)
    sim.place(*pose)
    ok, _ = sim.settle(0.3, 3.0)
    assert ok, "test box did not settle"
    sim.rest_z = float(sim.data.xpos[sim.body][2])
    return sim


def centred_push(sim, box, travel_past_contact, speed=0.02, face="-x", offset=0.0):
    """Pushes a face at an offset along its inward normal; returns (start pose, end pose, path,
    per-step forces, index of the first contact step, index of the stop step)."""
    start = sim.pose()
    gap = 0.01
    n_move = round((gap + travel_past_contact) / speed / gen.SAMPLE_S)
    xy, d = gen.plan_push(box, start, face, offset, 0.0, gap, 0.0, speed)
    path, forces, _ = gen.push_once(sim, xy, d, speed, n_move)
    first = next(i for i, f in enumerate(forces) if np.linalg.norm(f) > 0)
    stop = round(n_move * gen.SAMPLE_S / sim.s.timestep)
    return start, sim.pose(), path, forces, d, first, stop


def report(name, ok, text):
    print(f"[{'PASS' if ok else 'FAIL'}] {name}: {text}")
    return ok


def check_straight(settings):
    """(1) A uniform box pushed through its centre of friction along a face normal translates."""
    ok = True
    for kind in ("uniform", "corners"):
        box = test_box(kind)
        sim = settled(box, settings, (0.0, 0.0, 0.3))
        start, end, _, _, d, _, _ = centred_push(sim, box, 0.05)
        moved = math.hypot(end[0] - start[0], end[1] - start[1])
        dturn = math.degrees(gen.wrap(end[2] - start[2]))
        # Sideways drift: displacement across the push direction.
        side = abs(-(end[0] - start[0]) * d[1] + (end[1] - start[1]) * d[0])
        ok &= report(f"straight push ({kind})", abs(dturn) < 0.1 and side < 1e-4,
                     f"moved {moved * 100:.2f} cm, heading change {dturn:+.4f} deg (< 0.1), "
                     f"sideways {side * 1e6:.1f} um (< 100)")
    return ok


def sliding_force(settings, mu, m, mu_p, z, pusher_z=None):
    s = gen.Settings(settings.timestep, settings.impratio, settings.solref, pusher_z or settings.pusher_z)
    box = test_box("uniform", m=m, mu=mu, mu_p=mu_p, z=z, r=min(0.010, z))
    sim = settled(box, s)
    _, _, _, forces, d, first, stop = centred_push(sim, box, 0.05)
    # Steady sliding: from 0.5 s after first contact until 0.2 s before the pusher stops.
    lo, hi = first + round(0.5 / s.timestep), stop - round(0.2 / s.timestep)
    f = np.array(forces[lo:hi])
    along = f[:, 0] * d[0] + f[:, 1] * d[1]
    return float(along.mean()) / (mu * m * gen.GRAVITY), float(along.std()) / (mu * m * gen.GRAVITY), \
        float(np.mean(f[:, 2]))


def check_force(settings):
    """(2) The steady sliding push force along the push is mu m g."""
    ok = True
    for mu, m, mu_p, z in ((0.4, 0.4, 0.3, 0.0125), (0.15, 0.15, 0.1, 0.0125), (0.8, 0.8, 0.5, 0.0125)):
        ratio, sd, fz = sliding_force(settings, mu, m, mu_p, z)
        ok &= report(f"sliding force mu={mu} m={m} mu_pusher={mu_p} push height {z * 1e3:.1f} mm",
                     abs(ratio - 1) < 0.05,
                     f"mean along push / (mu m g) = {ratio:.4f} (1 +- 0.05); per-step sd {sd:.3f}; "
                     f"mean vertical force on box {fz:+.4f} N")
    # Higher pushes, for the record: the pitching moment unloads the trailing supports, which
    # then hop, and the sliding force drops a few per cent below mu m g.
    for z in (0.020, 0.030):
        ratio, _, _ = sliding_force(settings, 0.4, 0.4, 0.3, z)
        print(f"       (push height {z * 1e3:.0f} mm of a 50 mm box: force / (mu m g) = {ratio:.4f})")
    # The same with a fully kinematic sphere (no vertical freedom), for the record: MuJoCo's
    # sliding supports drift upwards and the pusher's friction then presses the box down.
    ratio, _, fz = sliding_force(settings, 0.4, 0.4, 0.3, 0.0125, pusher_z="kinematic")
    print(f"       (fully kinematic pusher, mu_pusher 0.3: force / (mu m g) = {ratio:.4f}, "
          f"vertical force on box {fz:+.3f} N: not used)")
    return ok


def check_rest(settings):
    """(3) Static friction: an untouched box stays put, and creep under a steady side load."""
    ok = True
    for kind in ("corners", "uniform", "ring", "random"):
        box = test_box(kind)
        sim = settled(box, settings, (0.05, -0.02, 1.0))
        p0 = sim.pose()
        for _ in range(round(2.0 / settings.timestep)):
            sim.step()
        p1 = sim.pose()
        drift = math.hypot(p1[0] - p0[0], p1[1] - p0[1])
        turn = math.degrees(gen.wrap(p1[2] - p0[2]))
        ok &= report(f"rest ({kind})", drift < 1e-4,
                     f"drift over 2 s {drift * 1e6:.3f} um (< 100), turn {turn:+.2e} deg")
    # Creep: a steady horizontal force of half the friction limit at the centre of mass.
    for imp in (1.0, settings.impratio, 100.0):
        s = gen.Settings(settings.timestep, imp, settings.solref, settings.pusher_z)
        box = test_box("corners")
        sim = settled(box, s)
        p0 = sim.pose()
        sim.data.xfrc_applied[sim.body, 0] = 0.5 * box["mu_table"] * box["mass_kg"] * gen.GRAVITY
        for _ in range(round(2.0 / s.timestep)):
            sim.step()
        creep = sim.pose()[0] - p0[0]
        print(f"       creep under a side load of 0.5 mu m g, impratio {imp:g}: {creep * 1e6:.1f} um in 2 s"
              + ("  (the generator's setting)" if imp == settings.impratio else ""))
    return ok


def quasi_static_turn(points, loads, c, n_in, mu):
    """Analytic heading rate per metre of pusher travel for a sticking point push.

    The box's support friction (Coulomb, loads fixed) must have no moment about the contact
    point c (the pusher applies a force there and no moment), and the contact point moves with
    the pusher (velocity n_in, unit). Solves for the turn rate w (rad per metre of travel)."""
    P = np.array(points)
    N = np.array(loads)

    def moment(w):
        rel = P - c
        v = n_in[None, :] + w * np.stack([-rel[:, 1], rel[:, 0]], axis=1)
        u = v / np.linalg.norm(v, axis=1)[:, None]
        f = -mu * N[:, None] * u
        return float(np.sum(rel[:, 0] * f[:, 1] - rel[:, 1] * f[:, 0]))
    lo, hi = -200.0, 200.0
    flo = moment(lo)
    for _ in range(200):
        mid = (lo + hi) / 2
        if (moment(mid) > 0) == (flo > 0):
            lo, flo = mid, moment(mid)
        else:
            hi = mid
    return (lo + hi) / 2


def check_turn(settings):
    """(5) An off-centre push turns the box at the rate quasi-static Coulomb friction predicts."""
    ok = True
    for kind, offset in (("uniform", 0.3), ("corners", 0.3), ("corners", -0.2), ("ring", 0.4), ("random", 0.35)):
        box = test_box(kind, mu_p=0.8)  # a high pusher friction keeps the contact sticking
        sim = settled(box, settings)
        rest_loads = sim.support_loads()
        hl, hb = box["length_m"] / 2, box["breadth_m"] / 2
        # A push on face -x along +x; gen.plan_push puts its contact at body y = -offset * hb.
        c = np.array([-hl, -offset * hb])
        speed, gap, past = 0.02, 0.01, 0.012
        n_move = round((gap + past) / speed / gen.SAMPLE_S)
        xy, d = gen.plan_push(box, sim.pose(), "-x", offset, 0.0, gap, 0.0, speed)
        samples = []
        gen.push_once(sim, xy, d, speed, n_move,
                      on_sample=lambda s: samples.append((s.pose(), s.support_loads(), s.pusher_xy)))
        # Heading against pusher travel, 3-10 mm past the first contact (steady, geometry
        # barely changed): a straight-line fit.
        s_past = np.array([(p[0] - xy[0]) - gap for _, _, p in samples])
        th = np.array([pose[2] for pose, _, _ in samples])
        sel = (s_past > 0.003) & (s_past < 0.010)
        sim_rate = float(np.polyfit(s_past[sel], th[sel], 1)[0])
        push_loads = np.mean([l for (_, l, _), k in zip(samples, sel) if k], axis=0)
        w_rest = quasi_static_turn(box["support_points_body_m"], rest_loads, c, np.array([1.0, 0.0]), box["mu_table"])
        w_push = quasi_static_turn(box["support_points_body_m"], push_loads, c, np.array([1.0, 0.0]), box["mu_table"])
        # Loose bound: MuJoCo's sliding point supports hop (see the docs), so the load under
        # each support during the push is not the load at rest; 25 % is what this check holds.
        ok &= report(f"turn rate ({kind}, offset {offset:+.2f})", abs(sim_rate - w_rest) < 0.25 * abs(w_rest),
                     f"MuJoCo {sim_rate:+.3f} rad/m; quasi-static Coulomb {w_rest:+.3f} rad/m with the "
                     f"loads at rest ({(sim_rate / w_rest - 1) * 100:+.0f} %, within 25 %), "
                     f"{w_push:+.3f} with the mean sampled loads during the push")
    return ok


def check_determinism(settings):
    """(4) Same seed, byte-identical output, whatever the number of workers."""
    a = gen.generate(3, 3, 7, settings, 1, gen.KINDS)
    b = gen.generate(3, 3, 7, settings, 2, gen.KINDS)
    same = a[0] == b[0] and json.dumps(a[1]) == json.dumps(b[1])
    return report("determinism", same, f"3 boxes x 3 pushes twice (1 and 2 workers): "
                  f"{'byte-identical' if same else 'DIFFERENT'} ({len(a[0])} bytes)")


def run_checks(settings):
    print(f"MuJoCo {mujoco.__version__}, settings {settings.as_dict()}")
    results = [check_straight(settings), check_force(settings), check_rest(settings),
               check_determinism(settings), check_turn(settings)]
    print("all checks passed" if all(results) else "SOME CHECKS FAILED")
    return 0 if all(results) else 1


if __name__ == "__main__":
    sys.exit(run_checks(gen.Settings()))
