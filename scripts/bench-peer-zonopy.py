#!/usr/bin/env python3
"""The ARMTD planning step in roahmlab's zonopy + zonopy-robots, one CPU thread, on the cases of
`rail bench plan` (same Panda boxes, state, K box and time windows), for the side-by-side in the
README. Measures; copies no code into rail.

Stages (process CPU time per case; medians printed): joint reachable sets (PiecewiseArmTrajectory,
K per joint centred where rail's first K is, rail's radius, rail's windows: t_p, t_f, dt), forward
kinematics, forward occupancy (position + rotation @ link box, reduce_indep(3)), constraint set-up
(obstacle buffered by the link set's independent generators, H-representation, every
link x obstacle x window: no cull) and one slice-and-check at the K centre. No NLP iterations.

Setup (zonopy and zonopy-robots from GitHub, the rest from PyPI):
    python3 -m venv V && V/bin/pip install torch numpy scipy matplotlib urchin
    V/bin/pip install --no-deps -e zonopy -e zonopy-robots
    rail bench plan --cases 20 --seed 1 --cases-out cases.json
    OMP_NUM_THREADS=1 V/bin/python scripts/bench-peer-zonopy.py cases.json
Import breakages met (zonopy 0.1.1 at 5deb3cc, zonopy-robots 0.0.2 at 6a5f3c1): zonopy imports
matplotlib without requiring it; zonopy-robots calls zp.polyZonotope(..., ids=) where zonopy's
argument is `id` (forwarded below instead of editing either package).
"""
import json, math, os, statistics, sys, tempfile, time, warnings

def write_panda_urdf(path):
    """rail's built-in Panda (crates/rail-robot/src/panda.rs: modified DH, one box per link, hand
    and fingers boxes) as a URDF with box collision geometry."""
    DH = [(0.0, 0.333, 0.0), (0.0, 0.0, -math.pi/2), (0.0, 0.316, math.pi/2), (0.0825, 0.0, math.pi/2),
          (-0.0825, 0.384, -math.pi/2), (0.0, 0.0, math.pi/2), (0.088, 0.0, math.pi/2), (0.0, 0.107, 0.0)]
    QMIN = [-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973]
    QMAX = [2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973]
    BOXES = [([-0.055, -0.129, -0.192], [0.055, 0.055, 0.055]), ([-0.055, -0.194, -0.055], [0.055, 0.055, 0.130]),
             ([-0.055, -0.055, -0.121], [0.138, 0.111, 0.055]), ([-0.138, -0.055, -0.055], [0.055, 0.124, 0.111]),
             ([-0.055, -0.055, -0.265], [0.055, 0.130, 0.052]), ([-0.048, -0.051, -0.044], [0.132, 0.082, 0.056]),
             ([-0.044, -0.044, 0.052], [0.081, 0.081, 0.107])]
    HAND = ([-0.032, -0.104, -0.026], [0.032, 0.100, 0.066])
    FINGERS = ([-0.011, -0.066, 0.0584], [0.011, 0.066, 0.1124])
    INERTIAL = '<inertial><mass value="1.0"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>'
    def link(name, box=None):
        if box is None:
            return f'<link name="{name}">{INERTIAL}</link>'
        lo, hi = box
        c = [(a + b) / 2 for a, b in zip(lo, hi)]
        s = [b - a for a, b in zip(lo, hi)]
        return (f'<link name="{name}">{INERTIAL}<collision><origin xyz="{c[0]} {c[1]} {c[2]}"/>'
                f'<geometry><box size="{s[0]} {s[1]} {s[2]}"/></geometry></collision></link>')

    def origin(a, d, alpha):
        # RotX(alpha) TransX(a) TransZ(d): translation (a, 0, 0) + RotX(alpha) (0, 0, d).
        return f'<origin xyz="{a} {-math.sin(alpha) * d} {math.cos(alpha) * d}" rpy="{alpha} 0 0"/>'

    parts = ['<robot name="panda_rail">', link("base")]
    for i in range(7):
        parts.append(link(f"link{i+1}", BOXES[i]))
        parent = "base" if i == 0 else f"link{i}"
        parts.append(f'<joint name="j{i+1}" type="revolute"><parent link="{parent}"/><child link="link{i+1}"/>'
                     f'{origin(*DH[i])}<axis xyz="0 0 1"/><limit lower="{QMIN[i]}" upper="{QMAX[i]}" effort="87" velocity="2.175"/></joint>')
    parts.append(link("link8"))
    parts.append(f'<joint name="j8" type="fixed"><parent link="link7"/><child link="link8"/>{origin(*DH[7])}</joint>')
    parts.append(link("hand", HAND))
    parts.append(f'<joint name="jhand" type="fixed"><parent link="link8"/><child link="hand"/><origin xyz="0 0 0" rpy="0 0 {-math.pi/4}"/></joint>')
    parts.append(link("fingers", FINGERS))
    parts.append('<joint name="jfingers" type="fixed"><parent link="hand"/><child link="fingers"/><origin xyz="0 0 0"/></joint>')
    parts.append('</robot>')
    with open(path, "w") as f:
        f.write("\n".join(parts))


warnings.filterwarnings("ignore")
import torch
torch.set_num_threads(1)
torch.set_default_dtype(torch.float64)
import numpy as np
import zonopy as zp
import zonopyrobots as zpr

# Import breakage: zonopy-robots (HEAD) calls zp.polyZonotope(..., ids=...), zonopy (HEAD) names
# that argument `id`. Forward it rather than edit either package.
_pz_init = zp.polyZonotope.__init__
def _pz_init_ids(self, *a, ids=None, **k):
    if ids is not None:
        k["id"] = ids
    _pz_init(self, *a, **k)
zp.polyZonotope.__init__ = _pz_init_ids

cases = json.load(open(sys.argv[1]))
urdf_path = os.path.join(tempfile.mkdtemp(), "panda_rail.urdf")
write_panda_urdf(urdf_path)
robot = zpr.ZonoArmRobot.load(urdf_path, device="cpu", dtype=torch.float64)
links = [l for l in robot.urdf.links if l.collision_mesh is not None]
stages = {k: [] for k in ["jrs", "fk", "fo", "constraints", "slice_check", "total"]}
for ci, c in enumerate(cases):
    q0, qd0 = np.array(c["q"]), np.array(c["qd"])
    tp, tf, dt = c["t_p"], c["t_f"], c["dt"]
    b_tf = tp * tf / 2.0  # rail's b(t_f) for this family: t_p (t_p + t_b) / 2
    r = c["k_span"] / b_tf
    kc = 2.0 * (np.array(c["reference"]) - q0 - qd0 * tp) / (tp * tp)
    jrs = zpr.JrsGenerator(robot, traj_class=zpr.trajectory.PiecewiseArmTrajectory, param_center=kc,
                           param_range=r, tplan=tp, tfinal=tf, tdiscretization=dt, batched=True, unique_tid=False)
    obs = [zp.zonotope(torch.vstack([torch.tensor(o["center"]),
                                     torch.tensor(o["rot"]).T * torch.tensor(o["half"])[:, None]]))
           for o in c["obstacles"]]
    t0 = time.process_time()
    R = jrs.gen_JRS(q0, qd0, np.zeros(7), only_R=True)
    t1 = time.process_time()
    fk = zpr.kinematics.forward_kinematics(list(R), robot)
    t2 = time.process_time()
    fo = {}
    for l in links:
        pos, rot = fk[l.name]
        fo[l.name] = (pos + rot @ robot.link_data[l].bounding_pz).reduce_indep(3)
    t3 = time.process_time()
    cons = []
    for name, f in fo.items():
        dep, indep = f.split_dep_indep()
        for o in obs:
            buffered = zp.batchZonotope(torch.cat([o.Z.unsqueeze(0).repeat(indep.batch_shape[0], 1, 1),
                                                   indep.generators], dim=-2))
            A, b = buffered.polytope()
            cons.append((dep, A, b))
    t4 = time.process_time()
    kappa = torch.zeros(jrs.num_q + 1)  # every id (k's and the time id) at 0
    n_viol = 0
    for dep, A, b in cons:
        x = dep.center_slice_all_dep(kappa[:len(jrs.id_map)])
        h = (A @ x.unsqueeze(-1)).squeeze(-1) - b
        # ARMTD's constraint -max(A c(k) - b) <= 0 is violated where the centre is inside.
        n_viol += int((torch.nan_to_num(h, nan=-1e9).max(-1).values <= 0).any())
    t5 = time.process_time()
    for k, v in zip(stages, [t1 - t0, t2 - t1, t3 - t2, t4 - t3, t5 - t4, t5 - t0]):
        stages[k].append(1e3 * v)
    print(f"case {ci}: total {1e3*(t5-t0):.1f} ms ({len(cons)} link-obstacle constraints over {R[0].batch_shape[0]} windows, "
          f"{n_viol} violated at the K centre); rail {c['rail_us_median']} us", flush=True)
    if ci == 0:
        # Sanity check of the URDF and the FK: window 0's hand set centre against a plain DH
        # forward kinematics at the window's mid time, k at the centre.
        import math
        t = dt / 2
        q = q0 + qd0 * t + 0.5 * kc * t * t
        T = np.eye(4)
        for i, (a, d, al) in enumerate([(0, .333, 0), (0, 0, -math.pi/2), (0, .316, math.pi/2), (.0825, 0, math.pi/2),
                                        (-.0825, .384, -math.pi/2), (0, 0, math.pi/2), (.088, 0, math.pi/2), (0, .107, 0)]):
            ca, sa = math.cos(al), math.sin(al)
            X = np.array([[1, 0, 0, a], [0, ca, -sa, -sa * d], [0, sa, ca, ca * d], [0, 0, 0, 1]])
            th = q[i] if i < 7 else 0.0
            Z = np.array([[math.cos(th), -math.sin(th), 0, 0], [math.sin(th), math.cos(th), 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]])
            T = T @ X @ Z
        c = np.array([0.0, -0.002, 0.02])
        rz = np.array([[math.cos(-math.pi/4), -math.sin(-math.pi/4), 0], [math.sin(-math.pi/4), math.cos(-math.pi/4), 0], [0, 0, 1]])
        p = T[:3, :3] @ (rz @ c) + T[:3, 3]
        x0 = fo["hand"].center_slice_all_dep(kappa[:len(jrs.id_map)])[0]
        print("sanity: hand centre, window 0: zonopy", [round(float(v), 4) for v in x0], "plain FK", [round(float(v), 4) for v in p])
med = {k: round(statistics.median(v), 2) for k, v in stages.items()}
rail_ms = statistics.median(c["rail_us_median"] for c in cases) / 1e3
print("zonopy medians (ms CPU):", json.dumps(med))
print(f"rail planner (whole call, incl. NLP and verification), median over the cases: {rail_ms:.3f} ms; "
      f"zonopy set-up + one slice / rail: {med['total'] / rail_ms:.0f}x")
