#!/usr/bin/env python3
"""Push logs from MuJoCo: boxes resting on small support spheres, pushed by a sphere.

An independent physics source for slp's learner (the project's own simulator is rapier plus
its own Coulomb friction solve; nothing here shares code or assumptions with it). Writes
`boxes.jsonl` in the push-log format (docs/push-log.md in the shared docs) and `truth.json`
with each box's hidden physics. See docs/mujoco-pushes.md for the model and the checks.

    python3 tools/mujoco-pushes/gen.py --boxes 30 --pushes 8 --seed 1 --out /work/data/mujoco-logs
    python3 tools/mujoco-pushes/gen.py --check
"""

import argparse
import json
import math
import multiprocessing
import os
import sys
import time

import mujoco
import numpy as np

GRAVITY = 9.81
SAMPLE_S = 0.010           # path and force sampling interval of the log
SUPPORT_RADIUS_M = 0.002   # the support spheres under the box
KINDS = ("corners", "uniform", "ring", "random", "edge-heavy")
FACES = ("+x", "-x", "+y", "-y")
# The box counts as at rest when its speeds stay below these for REST_HOLD_S.
REST_LIN_MPS = 2e-4
REST_ANG_RPS = 5e-3
REST_HOLD_S = 0.05
MAX_TILT_DEG = 10.0
MAX_LIFT_M = 0.002


class Settings:
    """Simulation settings shared by every box (recorded in truth.json)."""

    def __init__(self, timestep=0.001, impratio=10.0, solref=(0.02, 1.0), pusher_z="free"):
        self.timestep = timestep
        self.impratio = impratio
        self.solref = solref
        # "free": the pusher is kinematic in the table plane and carries no vertical load (a
        # massless vertical slide, reset to its height every step), so pusher-box friction acts
        # in the plane only; "kinematic": fully kinematic sphere. See the docs for why.
        self.pusher_z = pusher_z

    def as_dict(self):
        return {"timestep_s": self.timestep, "impratio": self.impratio,
                "solref": list(self.solref), "cone": "elliptic", "solver": "Newton",
                "support_condim": 3, "pusher_condim": 3, "pusher_z": self.pusher_z,
                "support_sphere_radius_m": SUPPORT_RADIUS_M}


# ----------------------------------------------------------------------------------------------
# Box description: shape, supports, mass distribution, friction.

def support_points(kind, length, breadth, rng):
    """Support positions (x, y) in the body frame, and the parameters that produced them."""
    hl, hb = length / 2, breadth / 2
    if kind == "corners":
        inset = float(rng.uniform(0.85, 0.95))
        pts = [(sx * inset * hl, sy * inset * hb) for sx in (-1, 1) for sy in (-1, 1)]
        return pts, {"inset": inset}
    if kind in ("uniform", "edge-heavy"):
        n = 5
        inset = 0.9
        g = np.linspace(-1.0, 1.0, n)
        pts = [(float(a * inset * hl), float(b * inset * hb)) for a in g for b in g]
        return pts, {"grid": n, "inset": inset}
    if kind == "ring":
        # Points on an inset ellipse (evenly spaced in angle), a support under the rim only.
        n = int(rng.integers(8, 17))
        inset = float(rng.uniform(0.8, 0.95))
        phase = float(rng.uniform(0, 2 * math.pi / n))
        pts = [(inset * hl * math.cos(phase + 2 * math.pi * i / n),
                inset * hb * math.sin(phase + 2 * math.pi * i / n)) for i in range(n)]
        return pts, {"shape": "ellipse", "points": n, "inset": inset, "phase_rad": phase}
    if kind == "random":
        n = int(rng.integers(5, 13))
        pts = [(float(rng.uniform(-0.9, 0.9) * hl), float(rng.uniform(-0.9, 0.9) * hb))
               for _ in range(n)]
        return pts, {"points": n, "extent": 0.9}
    raise ValueError(kind)


def hull_margin(points, c):
    """Signed distance from c to the edges of the convex hull of points (positive inside)."""
    pts = sorted(set((round(p[0], 12), round(p[1], 12)) for p in points))
    if len(pts) < 3:
        return -1.0

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
    lower, upper = [], []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    for p in reversed(pts):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    hull = lower[:-1] + upper[:-1]
    if len(hull) < 3:
        return -1.0
    margin = float("inf")
    for i in range(len(hull)):
        a, b = hull[i], hull[(i + 1) % len(hull)]
        ex, ey = b[0] - a[0], b[1] - a[1]
        d = (ex * (c[1] - a[1]) - ey * (c[0] - a[0])) / math.hypot(ex, ey)
        margin = min(margin, d)
    return margin


def sample_box(rng, kind):
    """A box's hidden physics for a support kind; resamples until it cannot tip."""
    while True:
        length = float(rng.uniform(0.05, 0.13))
        breadth = float(rng.uniform(0.05, 0.13))
        height = float(rng.uniform(0.03, 0.07))
        mass = float(rng.uniform(0.15, 0.8))
        mu = float(rng.uniform(0.15, 0.8))
        mu_pusher = float(rng.uniform(0.1, 0.5))
        pts, params = support_points(kind, length, breadth, rng)
        com = [0.0, 0.0, 0.0]
        if kind == "edge-heavy":
            # Centre of mass off the geometric centre by 10-20 % of the half sides along a
            # random direction (at least one axis strongly off).
            ang = rng.uniform(-math.pi, math.pi)
            frac = rng.uniform(0.10, 0.20)
            com = [float(frac * math.cos(ang) * length / 2 / max(abs(math.cos(ang)), abs(math.sin(ang)))),
                   float(frac * math.sin(ang) * breadth / 2 / max(abs(math.cos(ang)), abs(math.sin(ang)))),
                   0.0]
            params["com_offset_frac"] = [com[0] / (length / 2), com[1] / (breadth / 2)]
        margin = hull_margin(pts, com)
        if margin < 0.012:
            continue  # supports too bunched: the box would tip over its own supports
        # Push height: 40-60 % of the height, lowered until a sliding push cannot tip the box
        # over its leading supports (moment mu m g z < m g margin, with a 0.6 safety factor).
        z = float(rng.uniform(0.4, 0.6)) * height
        z = min(z, 0.6 * margin / mu)
        radius = float(rng.uniform(0.010, 0.020))
        radius = min(radius, z, height - z)  # sphere above the table and below the top edge
        if radius < 0.008:
            continue
        return {"kind": kind, "support_params": params,
                "length_m": length, "breadth_m": breadth, "height_m": height,
                "mass_kg": mass, "com_body_m": com, "mu_table": mu, "mu_pusher": mu_pusher,
                "pusher_radius_m": radius, "pusher_height_m": z,
                "support_points_body_m": [[float(p[0]), float(p[1])] for p in pts],
                "support_margin_m": margin}


def box_xml(box, settings):
    """The MJCF model of one box on the table and the pusher."""
    L, B, H = box["length_m"], box["breadth_m"], box["height_m"]
    m = box["mass_kg"]
    ixx = m * (B * B + H * H) / 12
    iyy = m * (L * L + H * H) / 12
    izz = m * (L * L + B * B) / 12
    cx, cy, cz = box["com_body_m"]
    sr = "%g %g" % settings.solref
    rs = SUPPORT_RADIUS_M
    mu, mup = box["mu_table"], box["mu_pusher"]
    sup, pairs = [], []
    for i, (x, y) in enumerate(box["support_points_body_m"]):
        # Support spheres touch the table exactly at the box's bottom face (z = -H/2).
        sup.append(f'<geom name="s{i}" type="sphere" size="{rs}" pos="{x!r} {y!r} {-H / 2 + rs!r}" '
                   f'contype="0" conaffinity="0" mass="0" rgba="0.8 0.2 0.2 1"/>')
        pairs.append(f'<pair geom1="table" geom2="s{i}" condim="3" '
                     f'friction="{mu!r} {mu!r} 0.005 0.0001 0.0001" solref="{sr}"/>')
    z_armature = 100.0 if settings.pusher_z == "kinematic" else 0.0
    return f"""<mujoco model="slp-push">
  <option timestep="{settings.timestep!r}" cone="elliptic" impratio="{settings.impratio!r}"
          solver="Newton" iterations="100" tolerance="1e-10" gravity="0 0 {-GRAVITY}"/>
  <worldbody>
    <geom name="table" type="plane" size="50 50 0.1" contype="0" conaffinity="0"/>
    <body name="box" pos="0 0 {H / 2!r}">
      <freejoint name="box"/>
      <inertial pos="{cx!r} {cy!r} {cz!r}" mass="{m!r}" diaginertia="{ixx!r} {iyy!r} {izz!r}"/>
      <geom name="shape" type="box" size="{L / 2!r} {B / 2!r} {H / 2!r}" contype="0" conaffinity="0"
            mass="0" rgba="0.6 0.6 0.7 0.5"/>
      {"".join(sup)}
    </body>
    <body name="pusher" pos="0 0 0" gravcomp="1">
      <joint name="px" type="slide" axis="1 0 0" armature="100"/>
      <joint name="py" type="slide" axis="0 1 0" armature="100"/>
      <joint name="pz" type="slide" axis="0 0 1" armature="{z_armature!r}"/>
      <geom name="pusher" type="sphere" size="{box["pusher_radius_m"]!r}" mass="0.001"
            contype="0" conaffinity="0"/>
    </body>
  </worldbody>
  <contact>
    {"".join(pairs)}
    <pair geom1="pusher" geom2="shape" condim="3" friction="{mup!r} {mup!r} 0.005 0.0001 0.0001"
          solref="{sr}"/>
  </contact>
</mujoco>"""


# ----------------------------------------------------------------------------------------------
# Simulation of one box.

def wrap(a):
    """Angle wrapped to (-pi, pi]."""
    a = math.atan2(math.sin(a), math.cos(a))
    return math.pi if a <= -math.pi else a


def yaw_of(q):
    w, x, y, z = q
    return wrap(math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))


def quat_yaw(theta):
    return [math.cos(theta / 2), 0.0, 0.0, math.sin(theta / 2)]


class BoxSim:
    """One box and the pusher in MuJoCo, stepped with the pusher prescribed in the plane."""

    PARK = (40.0, 40.0)  # where the pusher waits between pushes, far from the box

    def __init__(self, box, settings):
        self.box = box
        self.s = settings
        self.model = mujoco.MjModel.from_xml_string(box_xml(box, settings))
        self.data = mujoco.MjData(self.model)
        m = self.model
        # MuJoCo scales each contact's softness by the two bodies' mean inverse masses
        # (body_invweight0, computed from body masses, not joint armature). The pusher's body
        # is 1 g so its vertical slide carries no load, but it is kinematic in the plane: give
        # it the weight of a 100 kg body, so the pusher-box contact is as stiff as against an
        # immovable pusher (the stiffness is then set by the box alone, like the supports').
        m.body_invweight0[m.body("pusher").id] = [0.01, 0.0]
        self.body = m.body("box").id
        self.g_pusher = m.geom("pusher").id
        self.g_shape = m.geom("shape").id
        self.g_support = set(m.geom(f"s{i}").id for i in range(len(box["support_points_body_m"])))
        self.q_box = m.joint("box").qposadr[0]
        self.v_box = m.joint("box").dofadr[0]
        self.q_p = [m.joint(n).qposadr[0] for n in ("px", "py", "pz")]
        self.v_p = [m.joint(n).dofadr[0] for n in ("px", "py", "pz")]
        self.f6 = np.zeros(6)
        self.pusher_xy = self.PARK
        self.pusher_v = (0.0, 0.0)
        self.max_tilt = 0.0
        self.rest_z = None

    def place(self, x, y, theta):
        d = self.data
        d.qpos[self.q_box:self.q_box + 3] = [x, y, self.box["height_m"] / 2]
        d.qpos[self.q_box + 3:self.q_box + 7] = quat_yaw(theta)
        d.qvel[self.v_box:self.v_box + 6] = 0
        mujoco.mj_forward(self.model, self.data)

    def step(self):
        """One step with the pusher at its prescribed position and velocity."""
        d = self.data
        d.qpos[self.q_p[0]], d.qpos[self.q_p[1]] = self.pusher_xy
        d.qpos[self.q_p[2]] = self.box["pusher_height_m"]
        d.qvel[self.v_p[0]], d.qvel[self.v_p[1]] = self.pusher_v
        d.qvel[self.v_p[2]] = 0.0
        mujoco.mj_step(self.model, d)
        R = d.xmat[self.body].reshape(3, 3)
        self.max_tilt = max(self.max_tilt, math.degrees(math.acos(max(-1.0, min(1.0, R[2, 2])))))

    def pusher_force(self):
        """Contact force of the pusher on the box, world frame, summed over their contacts."""
        d = self.data
        f = np.zeros(3)
        if d.ncon == 0:
            return f
        geoms = d.contact.geom
        for j in np.nonzero(((geoms[:, 0] == self.g_pusher) & (geoms[:, 1] == self.g_shape)) |
                            ((geoms[:, 1] == self.g_pusher) & (geoms[:, 0] == self.g_shape)))[0]:
            mujoco.mj_contactForce(self.model, d, int(j), self.f6)
            # mj_contactForce gives the force in the contact frame (rows: normal, tangents),
            # exerted by geom1 on geom2; the normal points from geom1 to geom2.
            fw = d.contact.frame[j].reshape(3, 3).T @ self.f6[:3]
            f += fw if d.contact.geom[j][1] == self.g_shape else -fw
        return f

    def support_loads(self):
        """Normal force on each support sphere (N), in support order."""
        d = self.data
        loads = {g: 0.0 for g in self.g_support}
        for j in range(d.ncon):
            g1, g2 = d.contact.geom[j]
            g = g1 if g1 in self.g_support else (g2 if g2 in self.g_support else None)
            if g is not None:
                mujoco.mj_contactForce(self.model, d, j, self.f6)
                loads[g] += float(self.f6[0])
        return [loads[self.model.geom(f"s{i}").id] for i in range(len(self.g_support))]

    def speeds(self):
        v = self.data.qvel[self.v_box:self.v_box + 6]
        return float(np.linalg.norm(v[:3])), float(np.linalg.norm(v[3:]))

    def pose(self):
        p = self.data.xpos[self.body]
        return float(p[0]), float(p[1]), yaw_of(self.data.xquat[self.body])

    def lift(self):
        return float(self.data.xpos[self.body][2] - self.rest_z)

    def settle(self, min_s, max_s):
        """Steps until the box has been at rest for REST_HOLD_S (after at least min_s)."""
        dt = self.s.timestep
        hold = 0
        n = 0
        while n * dt < max_s:
            self.step()
            n += 1
            lin, ang = self.speeds()
            hold = hold + 1 if (lin < REST_LIN_MPS and ang < REST_ANG_RPS) else 0
            if n * dt >= min_s and hold * dt >= REST_HOLD_S:
                return True, n * dt
        return False, n * dt


def rot(theta, v):
    c, s = math.cos(theta), math.sin(theta)
    return (c * v[0] - s * v[1], s * v[0] + c * v[1])


def plan_push(box, pose, face, offset, angle, gap, travel, speed):
    """The pusher's straight line in the world for a push against a face of the box at pose.

    offset: contact point along the face as a fraction of the half face (-1..1); angle: push
    direction relative to the face's inward normal (rad); gap: normal distance from the sphere
    to the face at the start; travel: total pusher travel.
    """
    hl, hb = box["length_m"] / 2, box["breadth_m"] / 2
    normal = {"+x": (1.0, 0.0), "-x": (-1.0, 0.0), "+y": (0.0, 1.0), "-y": (0.0, -1.0)}[face]
    tangent = (-normal[1], normal[0])
    depth, half = (hl, hb) if face in ("+x", "-x") else (hb, hl)
    r = box["pusher_radius_m"]
    contact = (normal[0] * depth + tangent[0] * offset * half,
               normal[1] * depth + tangent[1] * offset * half)
    centre_at_contact = (contact[0] + normal[0] * r, contact[1] + normal[1] * r)
    d_body = rot(angle, (-normal[0], -normal[1]))
    back = gap / math.cos(angle)
    start_body = (centre_at_contact[0] - d_body[0] * back, centre_at_contact[1] - d_body[1] * back)
    x, y, th = pose
    sw = rot(th, start_body)
    dw = rot(th, d_body)
    return (x + sw[0], y + sw[1]), dw


def push_once(sim, start_xy, dirw, speed, n_move, on_sample=None):
    """Moves the pusher from start_xy along dirw at speed for n_move samples, then holds it
    until the box is at rest. Returns (path samples [t, x, y], per-step force on the box,
    largest lift of the box) or None if the box did not come to rest within 5 s. on_sample, if
    given, is called with the simulation at each sample (before its step)."""
    dt = sim.s.timestep
    steps_per_sample = round(SAMPLE_S / dt)
    move_steps = n_move * steps_per_sample
    sim.max_tilt = 0.0
    max_lift = 0.0
    forces, path = [], []
    step = 0
    hold = 0
    while True:
        moving = step < move_steps
        s = min(step, move_steps) * dt * speed
        p = (start_xy[0] + dirw[0] * s, start_xy[1] + dirw[1] * s)
        if step % steps_per_sample == 0:
            path.append([step * dt, p[0], p[1]])
            if on_sample:
                on_sample(sim)
            # The log ends on a sample after the pusher has stopped and the box is at rest.
            if step > move_steps and hold * dt >= REST_HOLD_S:
                return path, forces, max_lift
            if step * dt > move_steps * dt + 5.0:
                return None
        sim.pusher_xy = p
        sim.pusher_v = (dirw[0] * speed, dirw[1] * speed) if moving else (0.0, 0.0)
        sim.step()
        forces.append(sim.pusher_force())
        max_lift = max(max_lift, sim.lift())
        lin, ang = sim.speeds()
        hold = hold + 1 if (lin < REST_LIN_MPS and ang < REST_ANG_RPS) else 0
        step += 1


def run_box(args):
    """All pushes of one box: (log lines, truth entry, notes). Deterministic in (seed, box id)."""
    seed, box_id, kind, n_pushes, settings, attempt = args
    rng = np.random.default_rng([seed, box_id, attempt])
    box = sample_box(rng, kind)
    sim = BoxSim(box, settings)
    dt = settings.timestep
    x0, y0, th0 = float(rng.uniform(-0.1, 0.1)), float(rng.uniform(-0.1, 0.1)), float(rng.uniform(-math.pi, math.pi))
    sim.place(x0, y0, th0)
    ok, _ = sim.settle(0.3, 3.0)
    if not ok:
        return None, None, f"box {box_id}: did not come to rest on its supports"
    sim.rest_z = float(sim.data.xpos[sim.body][2])
    loads = sim.support_loads()
    total = sum(loads)
    pts = box["support_points_body_m"]
    cof = [sum(l * p[0] for l, p in zip(loads, pts)) / total, sum(l * p[1] for l, p in zip(loads, pts)) / total]
    truth = dict(box)
    truth.update({"box": box_id, "attempt": attempt,
                  "penetration_at_rest_m": box["height_m"] / 2 - sim.rest_z,
                  "support_loads_at_rest_N": loads,
                  "centre_of_friction_at_rest_body_m": cof,
                  "pushes": []})
    size = {"length_m": round(box["length_m"], 6), "breadth_m": round(box["breadth_m"], 6),
            "height_m": round(box["height_m"], 6)}
    source = f"mujoco-{mujoco.__version__} tools/mujoco-pushes/gen.py seed {seed}"
    faces = []
    while len(faces) < n_pushes:
        faces.extend(FACES[i] for i in rng.permutation(4))
    lines = []
    pose = sim.pose()
    for k in range(n_pushes):
        face = faces[k]
        offset = float(rng.uniform(-0.45, 0.45))
        angle = 0.0 if rng.uniform() < 0.6 else float(math.radians(rng.uniform(-25, 25)))
        gap = float(rng.uniform(0.01, 0.02))
        speed = float(rng.uniform(0.01, 0.03))
        travel = float(rng.uniform(0.03, 0.08))
        # The pusher moves for a whole number of samples, so it stops exactly on a sample.
        n_move = max(1, round(travel / speed / SAMPLE_S))
        travel = n_move * SAMPLE_S * speed
        steps_per_sample = round(SAMPLE_S / dt)
        start_xy, dirw = plan_push(box, pose, face, offset, angle, gap, travel, speed)
        res = push_once(sim, start_xy, dirw, speed, n_move)
        if res is None:
            return None, None, f"box {box_id} push {k}: box still moving 5 s after the pusher stopped"
        path, forces, max_lift = res
        if sim.max_tilt > MAX_TILT_DEG or max_lift > MAX_LIFT_M:
            return None, None, (f"box {box_id} push {k}: tipped (tilt {sim.max_tilt:.1f} deg, "
                                f"lift {max_lift * 1e3:.2f} mm)")
        # Park the pusher away from the box and let any contact preload relax, so the recorded
        # end is the pose the next push starts from.
        before = sim.pose()
        sim.pusher_xy, sim.pusher_v = sim.PARK, (0.0, 0.0)
        sim.settle(0.05, 2.0)
        end = sim.pose()
        release = math.hypot(end[0] - before[0], end[1] - before[1])
        # Force samples: mean of the per-step forces in the sample interval centred on t
        # (MuJoCo's point supports chatter at ~50 Hz while sliding; the mean over 10 ms is the
        # force the box feels, the single-step value is mostly that chatter).
        force = []
        for t, _, _ in path:
            i = round(t / dt)
            lo, hi = max(0, i - steps_per_sample // 2), min(len(forces), i + steps_per_sample // 2)
            f = np.mean(forces[lo:hi], axis=0) if hi > lo else np.zeros(3)
            force.append([round(t, 3), round(float(f[0]), 5), round(float(f[1]), 5)])
        rec = {"box": box_id, "size": size,
               "start": {"x_m": round(pose[0], 7), "y_m": round(pose[1], 7), "theta_rad": round(pose[2], 7)},
               "end": {"x_m": round(end[0], 7), "y_m": round(end[1], 7), "theta_rad": round(end[2], 7)},
               "pusher": {"radius_m": round(box["pusher_radius_m"], 6),
                          "path": [[round(t, 3), round(px, 7), round(py, 7)] for t, px, py in path]},
               "force": force, "source": source}
        lines.append(json.dumps(rec, separators=(",", ":")))
        truth["pushes"].append({"face": face, "offset_frac": offset, "angle_deg": math.degrees(angle),
                                "gap_m": gap, "speed_mps": speed, "travel_m": travel,
                                "max_tilt_deg": sim.max_tilt, "max_lift_m": max_lift,
                                "release_shift_m": release,
                                "moved_m": math.hypot(end[0] - pose[0], end[1] - pose[1]),
                                "turned_deg": math.degrees(wrap(end[2] - pose[2]))})
        pose = end
    return lines, truth, None


# ----------------------------------------------------------------------------------------------
# Generation.

def generate(n_boxes, n_pushes, seed, settings, workers, kinds, max_attempts=5):
    """All boxes: (jsonl text, truth dict, summary lines)."""
    t0 = time.time()
    pending = {b: 0 for b in range(n_boxes)}
    results = {}
    notes = []
    while pending:
        jobs = [(seed, b, kinds[b % len(kinds)], n_pushes, settings, a) for b, a in sorted(pending.items())]
        if workers > 1:
            with multiprocessing.get_context("fork").Pool(workers) as pool:
                outs = pool.map(run_box, jobs, chunksize=1)
        else:
            outs = [run_box(j) for j in jobs]
        for job, (lines, truth, note) in zip(jobs, outs):
            b, a = job[1], job[5]
            if note:
                notes.append(f"dropped (attempt {a}): {note}")
                if a + 1 >= max_attempts:
                    del pending[b]
                    notes.append(f"box {b}: gave up after {max_attempts} attempts")
                else:
                    pending[b] = a + 1
            else:
                results[b] = (lines, truth)
                del pending[b]
    text = "".join(line + "\n" for b in sorted(results) for line in results[b][0])
    truth = {"generator": "tools/mujoco-pushes/gen.py", "mujoco": mujoco.__version__,
             "numpy": np.__version__, "seed": seed, "pushes_per_box": n_pushes,
             "settings": settings.as_dict(),
             "boxes": [results[b][1] for b in sorted(results)],
             "dropped": notes}
    counts = {}
    for b in results:
        counts[results[b][1]["kind"]] = counts.get(results[b][1]["kind"], 0) + 1
    summary = [f"{len(results)} boxes x {n_pushes} pushes in {time.time() - t0:.1f} s; kinds {counts}"]
    summary += notes
    return text, truth, summary


def write_outputs(out, text, truth):
    os.makedirs(out, exist_ok=True)
    for name, content in (("boxes.jsonl", text), ("truth.json", json.dumps(truth, indent=1) + "\n")):
        tmp = os.path.join(out, name + ".tmp")
        with open(tmp, "w") as f:
            f.write(content)
        os.replace(tmp, os.path.join(out, name))


def positive_int(s):
    try:
        v = int(s)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {s!r}")
    if v < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {v}")
    return v


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--boxes", type=positive_int, default=30, help="number of boxes (default 30)")
    ap.add_argument("--pushes", type=positive_int, default=8, help="pushes per box (default 8)")
    ap.add_argument("--seed", type=int, default=1, help="random seed (default 1)")
    ap.add_argument("--out", help="output directory for boxes.jsonl and truth.json")
    ap.add_argument("--kinds", default=",".join(KINDS),
                    help=f"comma-separated support kinds, cycled over the boxes (default {','.join(KINDS)})")
    ap.add_argument("--workers", type=positive_int, default=min(4, os.cpu_count() or 1),
                    help="worker processes (output does not depend on it)")
    ap.add_argument("--timestep", type=float, default=0.001, help="MuJoCo timestep, s (default 0.001)")
    ap.add_argument("--impratio", type=float, default=10.0, help="MuJoCo impratio (default 10)")
    ap.add_argument("--pusher-z", choices=("free", "kinematic"), default="free",
                    help="pusher's vertical freedom (default free: no vertical friction load)")
    ap.add_argument("--check", action="store_true", help="run the physics self-checks and exit")
    a = ap.parse_args(argv)
    kinds = tuple(k.strip() for k in a.kinds.split(",") if k.strip())
    bad = [k for k in kinds if k not in KINDS]
    if bad or not kinds:
        ap.error(f"--kinds: unknown kind(s) {bad or a.kinds!r}; choose from {', '.join(KINDS)}")
    if not (1e-4 <= a.timestep <= 0.005) or abs(SAMPLE_S / a.timestep - round(SAMPLE_S / a.timestep)) > 1e-9:
        ap.error(f"--timestep {a.timestep}: must be 0.1-5 ms and divide the 10 ms sample interval")
    if a.impratio < 1:
        ap.error(f"--impratio {a.impratio}: must be >= 1")
    settings = Settings(timestep=a.timestep, impratio=a.impratio, pusher_z=a.pusher_z)
    if a.check:
        import check
        return check.run_checks(settings)
    if not a.out:
        ap.error("--out DIR is required (or --check)")
    if os.path.exists(a.out) and not os.path.isdir(a.out):
        ap.error(f"--out {a.out}: exists and is not a directory")
    text, truth, summary = generate(a.boxes, a.pushes, a.seed, settings, a.workers, kinds)
    write_outputs(a.out, text, truth)
    for line in summary:
        print(line, file=sys.stderr)
    print(f"wrote {os.path.join(a.out, 'boxes.jsonl')} and truth.json", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
