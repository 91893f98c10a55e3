"""MuJoCo speed anchor of wary's sim bench (issue #6): the project's ANYmal D primitive model on a
20 m x 20 m mixed-terrain heightfield, explicit PD torques at dt 0.005, one thread.

Install (into the anchors venv):

    .venv-anchors/bin/pip install mujoco

Run (one thread, from the repository root):

    OMP_NUM_THREADS=1 .venv-anchors/bin/python benches/anchors/mujoco_anymal.py \
        --seed 0 --out runs/mujoco_anymal

Model: built at run time from `assets/anymal_d/anymal_d.urdf` (the file wary-sim loads), converted
to MJCF by this script: a free base, 12 hinges in wary's table order LF, RF, LH, RH x HAA, HFE, KFE,
the URDF's masses, centres of mass and full inertia tensors, and its collision primitives as
wary-sim uses them: the base box, per thigh its box and the knee-end cylinder, per shank the shank
tube and the foot sphere, cylinders turned into capsules of the same overall length (a ball where
the cylinder is shorter than it is wide), as wary-sim does (`--cylinders` keeps the cylinders). HAA
limits are kept; the +-3 pi HFE/KFE limits can never bind and are left out (wary-sim drops them too).
Robot geoms collide with the ground only (contype 1 / conaffinity 0 against the ground's 0 / 1),
friction 1 (MuJoCo's default torsional and rolling friction). No joint damping, armature or
friction loss.

Terrain: one `hfield` of 401 x 401 samples (20 m x 20 m at 0.05 m), seeded: a smooth field (six
random plane waves, wavelengths 2-6 m, +-0.1 m in all), uniform +-0.05 m roughness on a 0.2 m
lattice upsampled bilinearly and quantised to 0.005 m (legged_gym's random_uniform_terrain, as
wary's rough tiles), and 16 random rectangular steps of 1-2 m side, +-(0.05-0.15) m.

Control: tau = kp (q* - q) - kd qd with kp 80, kd 2, clamped to +-80 N m, computed every physics
step (dt 0.005) and written to `ctrl` of 12 motor actuators (ctrlrange +-80 clamps it). With
`--pd actuator` the same law is MuJoCo's own position actuator (kp 80, kv 2, forcerange +-80),
evaluated inside mj_step, the target written once per policy step and `mj_step(nstep=4)`: this
shows what the Python loop costs. Default integrator (Euler) and solver settings, reported in the
JSON; `--integrators default,implicitfast` times `implicitfast` as well (it treats the actuator kv
implicitly; the Python PD is an explicit force under either integrator).

Cases: (a) `hold`: targets = the standing pose (wary's default pose HFE +-0.4, KFE -+0.8 rad, base
0.6 m above the terrain at reset); (b) `random`: targets = standing pose + uniform +-0.3 rad offsets
resampled every 4 physics steps (the 50 Hz policy rate; offsets drawn before timing). Each robot is
checked once per policy step and reset to the standing pose when it has fallen (base z axis below
0.5 upright or base 0.35 m lower than at reset); the JSON counts the resets. N = 1 robot, and N = 64
robots as 64 `MjData` of one model, spread over the terrain on an 8 x 8 grid, stepped in turn.

Timing: per configuration one warm-up run, then `--runs` runs of `--steps` physics steps (over all
robots), each timed with `time.perf_counter` and `time.process_time`; the medians are reported, as
physics steps/s and policy steps/s (/4).

Output: `result.json` in `--out` (model summary, settings, per-run figures, medians), one line per
configuration on stdout, and a last summary line with the headline figures (N = 1, Python PD,
default integrator).
"""

import argparse
import json
import math
import os
import platform
import statistics
import time
import xml.etree.ElementTree as ET

os.environ.setdefault("OMP_NUM_THREADS", "1")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
URDF = os.path.join(REPO, "assets", "anymal_d", "anymal_d.urdf")

LEGS = ["LF", "RF", "LH", "RH"]
JOINTS = [f"{leg}_{j}" for leg in LEGS for j in ["HAA", "HFE", "KFE"]]
# wary-sim's RobotConfig::default(): standing pose (table order) and base height at reset.
STAND = np.array([0.0, 0.4, -0.8, 0.0, 0.4, -0.8, 0.0, -0.4, 0.8, 0.0, -0.4, 0.8])
BASE_HEIGHT = 0.6
KP, KD, TAU_MAX = 80.0, 2.0, 80.0
DT, DECIMATION = 0.005, 4
OFFSET = 0.3
# wary-sim's forward-kinematics golden (crates/sim/src/robot.rs): foot centres in the base frame.
FOOT_Q0 = (0.473, 0.309608847, -0.647076803)
FOOT_STAND = (0.495121220, 0.309608847, -0.557055369)

HF_SIZE, HF_RES = 20.0, 0.05


def floats(s, n=3):
    v = [float(x) for x in (s or " ".join(["0"] * n)).split()]
    assert len(v) == n, s
    return v


def rpy_quat(rpy):
    """URDF fixed-axis roll-pitch-yaw (R = Rz Ry Rx) as a MuJoCo quaternion (w x y z)."""
    r, p, y = (0.5 * a for a in rpy)
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return [
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ]


def fmt(v):
    return " ".join(f"{x:.9g}" for x in v)


def pose_attrs(el, origin):
    if origin is None:
        return
    xyz = floats(origin.get("xyz"))
    rpy = floats(origin.get("rpy"))
    el.set("pos", fmt(xyz))
    if any(abs(a) > 0 for a in rpy):
        el.set("quat", fmt(rpy_quat(rpy)))


def urdf_to_mjcf(urdf_path, cylinders, actuator_pd, hf_half, hf_elev, hf_base, hf_n):
    """Converts the project URDF to an MJCF string (floating base, collisions vs the ground only)."""
    robot = ET.parse(urdf_path).getroot()
    links = {ln.get("name"): ln for ln in robot.findall("link")}
    children = {}
    for j in robot.findall("joint"):
        children.setdefault(j.find("parent").get("link"), []).append(j)
    child_links = {j.find("child").get("link") for j in robot.findall("joint")}
    (root,) = [n for n in links if n not in child_links]

    mj = ET.Element("mujoco", model="anymal_d_wary")
    ET.SubElement(mj, "compiler", angle="radian", autolimits="true")
    ET.SubElement(mj, "option", timestep=str(DT))
    asset = ET.SubElement(mj, "asset")
    ET.SubElement(
        asset,
        "hfield",
        name="terrain",
        nrow=str(hf_n),
        ncol=str(hf_n),
        size=fmt([hf_half, hf_half, hf_elev, hf_base]),
    )
    world = ET.SubElement(mj, "worldbody")
    ET.SubElement(
        world, "geom", name="ground", type="hfield", hfield="terrain", contype="0", conaffinity="1",
        friction="1 0.005 0.0001",
    )
    stats = {"collision_geoms": {}}

    def add_link(body, name):
        link = links[name]
        inertial = link.find("inertial")
        if inertial is not None:
            ine = ET.SubElement(body, "inertial")
            pose_attrs(ine, inertial.find("origin"))
            ine.set("mass", inertial.find("mass").get("value"))
            i = inertial.find("inertia")
            ine.set("fullinertia", fmt([float(i.get(k)) for k in ["ixx", "iyy", "izz", "ixy", "ixz", "iyz"]]))
        for c in link.findall("collision"):
            g = ET.SubElement(body, "geom", contype="1", conaffinity="0", friction="1 0.005 0.0001")
            g.set("group", "1")
            pose_attrs(g, c.find("origin"))
            geo = c.find("geometry")[0]
            if geo.tag == "box":
                g.set("type", "box")
                g.set("size", fmt([0.5 * x for x in floats(geo.get("size"))]))
            elif geo.tag == "sphere":
                g.set("type", "sphere")
                g.set("size", geo.get("radius"))
            elif geo.tag == "cylinder":
                r, h = float(geo.get("radius")), 0.5 * float(geo.get("length"))
                if cylinders:
                    g.set("type", "cylinder")
                    g.set("size", fmt([r, h]))
                elif h > r:
                    g.set("type", "capsule")
                    g.set("size", fmt([r, h - r]))
                else:
                    g.set("type", "sphere")
                    g.set("size", fmt([r]))
            else:
                raise ValueError(f"{name}: unsupported collision geometry {geo.tag}")
            kind = g.get("type")
            stats["collision_geoms"][kind] = stats["collision_geoms"].get(kind, 0) + 1
        for j in children.get(name, []):
            child = j.find("child").get("link")
            jtype = j.get("type")
            if jtype == "fixed":
                # The foot frames: a site at the sphere centre (a frame without mass or geometry).
                site = ET.SubElement(body, "site", name=child)
                pose_attrs(site, j.find("origin"))
                assert not links[child].findall("collision") and links[child].find("inertial") is None
                assert child not in children
                continue
            assert jtype == "revolute", jtype
            b = ET.SubElement(body, "body", name=child)
            pose_attrs(b, j.find("origin"))
            jt = ET.SubElement(b, "joint", name=j.get("name"), type="hinge")
            jt.set("axis", fmt(floats(j.find("axis").get("xyz"))))
            lim = j.find("limit")
            lo, hi = float(lim.get("lower")), float(lim.get("upper"))
            if lo > -math.pi or hi < math.pi:
                jt.set("range", fmt([lo, hi]))
            add_link(b, child)

    base = ET.SubElement(world, "body", name=root, pos=f"0 0 {BASE_HEIGHT}")
    ET.SubElement(base, "freejoint", name="root")
    add_link(base, root)

    act = ET.SubElement(mj, "actuator")
    for name in JOINTS:
        if actuator_pd:
            ET.SubElement(
                act, "position", name=name, joint=name, kp=str(KP), kv=str(KD),
                forcerange=f"{-TAU_MAX} {TAU_MAX}",
            )
        else:
            ET.SubElement(act, "motor", name=name, joint=name, ctrlrange=f"{-TAU_MAX} {TAU_MAX}")
    return ET.tostring(mj, encoding="unicode"), stats


def make_terrain(seed):
    """Heights (m) on the (n, n) sample grid, row = y, column = x, from -10 m to +10 m."""
    rng = np.random.default_rng(seed)
    n = int(round(HF_SIZE / HF_RES)) + 1
    xs = np.linspace(-HF_SIZE / 2, HF_SIZE / 2, n)
    x, y = np.meshgrid(xs, xs)
    h = np.zeros((n, n))
    amps = rng.uniform(0.5, 1.0, 6)
    amps *= 0.1 / amps.sum()
    for a in amps:
        lam = rng.uniform(2.0, 6.0)
        th = rng.uniform(0, 2 * np.pi)
        ph = rng.uniform(0, 2 * np.pi)
        h += a * np.sin(2 * np.pi / lam * (np.cos(th) * x + np.sin(th) * y) + ph)
    # Roughness: uniform +-0.05 m on a 0.2 m lattice, bilinear, quantised to 0.005 m.
    k = int(round(0.2 / HF_RES))
    m = (n - 1) // k + 1
    lat = rng.uniform(-0.05, 0.05, (m, m))
    u = np.arange(n) / k
    i0 = np.minimum(u.astype(int), m - 2)
    f = u - i0
    rows = lat[i0] * (1 - f)[:, None] + lat[i0 + 1] * f[:, None]
    rough = rows[:, i0] * (1 - f)[None, :] + rows[:, i0 + 1] * f[None, :]
    h += np.round(rough / 0.005) * 0.005
    # Steps: random rectangles of 1-2 m side.
    for _ in range(16):
        cx, cy = rng.uniform(-9, 9, 2)
        wx, wy = rng.uniform(1.0, 2.0, 2)
        dz = rng.uniform(0.05, 0.15) * rng.choice([-1.0, 1.0])
        h[(np.abs(x - cx) < wx / 2) & (np.abs(y - cy) < wy / 2)] += dz
    return h


def height_at(h, px, py):
    """Bilinear terrain height at world (px, py)."""
    n = h.shape[0]
    u = (px + HF_SIZE / 2) / HF_RES
    v = (py + HF_SIZE / 2) / HF_RES
    i = min(max(int(v), 0), n - 2)
    j = min(max(int(u), 0), n - 2)
    fu, fv = u - j, v - i
    return (
        h[i, j] * (1 - fu) * (1 - fv)
        + h[i, j + 1] * fu * (1 - fv)
        + h[i + 1, j] * (1 - fu) * fv
        + h[i + 1, j + 1] * fu * fv
    )


class Sim:
    def __init__(self, args, actuator_pd, integrator):
        self.h = make_terrain(args.seed)
        hmin, hmax = float(self.h.min()), float(self.h.max())
        n = self.h.shape[0]
        xml, self.geom_stats = urdf_to_mjcf(
            URDF, args.cylinders, actuator_pd, HF_SIZE / 2, hmax - hmin, 0.5, n
        )
        self.m = mujoco.MjModel.from_xml_string(xml)
        self.m.hfield_data[:] = ((self.h - hmin) / (hmax - hmin)).ravel().astype(np.float32)
        g = mujoco.mj_name2id(self.m, mujoco.mjtObj.mjOBJ_GEOM, "ground")
        self.m.geom_pos[g] = [0.0, 0.0, hmin]
        if integrator is not None:
            self.m.opt.integrator = integrator
        self.actuator_pd = actuator_pd
        # Joint order check: qpos/qvel addresses in wary's table order.
        self.qadr = [self.m.jnt_qposadr[mujoco.mj_name2id(self.m, mujoco.mjtObj.mjOBJ_JOINT, j)] for j in JOINTS]
        self.vadr = [self.m.jnt_dofadr[mujoco.mj_name2id(self.m, mujoco.mjtObj.mjOBJ_JOINT, j)] for j in JOINTS]
        assert self.qadr == list(range(7, 19)) and self.vadr == list(range(6, 18)), (self.qadr, self.vadr)
        for k, j in enumerate(JOINTS):
            assert mujoco.mj_id2name(self.m, mujoco.mjtObj.mjOBJ_ACTUATOR, k) == j
        self.base = mujoco.mj_name2id(self.m, mujoco.mjtObj.mjOBJ_BODY, "base")
        self.feet = [mujoco.mj_name2id(self.m, mujoco.mjtObj.mjOBJ_SITE, f"{leg}_FOOT") for leg in LEGS]
        self.stand_feet = self.foot_fk(STAND)

    def foot_fk(self, q):
        """Foot-site positions in the base frame for joint angles q (base at the origin, unrotated)."""
        d = mujoco.MjData(self.m)
        d.qpos[:3] = 0
        d.qpos[3:7] = [1, 0, 0, 0]
        d.qpos[7:] = q
        mujoco.mj_kinematics(self.m, d)
        return np.array([d.site_xpos[s] for s in self.feet])

    def spawn_z(self, x, y):
        """Base height at reset: `BASE_HEIGHT` above the highest terrain point under the four feet."""
        feet = self.stand_feet
        return BASE_HEIGHT + max(height_at(self.h, x + f[0], y + f[1]) for f in feet)

    def reset(self, d, x, y):
        mujoco.mj_resetData(self.m, d)
        d.qpos[0:3] = [x, y, self.spawn_z(x, y)]
        d.qpos[3:7] = [1, 0, 0, 0]
        d.qpos[7:] = STAND
        if self.actuator_pd:
            d.ctrl[:] = STAND
        mujoco.mj_forward(self.m, d)


def summary(sim):
    m = sim.m
    q0 = sim.foot_fk(np.zeros(12))
    sx, sy = np.array([1, 1, -1, -1]), np.array([1, -1, 1, -1])
    exp0 = np.stack([FOOT_Q0[0] * sx, FOOT_Q0[1] * sy, np.full(4, FOOT_Q0[2])], 1)
    exps = np.stack([FOOT_STAND[0] * sx, FOOT_STAND[1] * sy, np.full(4, FOOT_STAND[2])], 1)
    fk_err = float(max(np.abs(q0 - exp0).max(), np.abs(sim.stand_feet - exps).max()))
    ranges = {}
    for j in JOINTS:
        i = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j)
        ranges[j] = [float(x) for x in m.jnt_range[i]] if m.jnt_limited[i] else None
    radius = {
        mujoco.mjtGeom(t).name: sorted({round(float(s[0]), 6) for s, tt in zip(m.geom_size, m.geom_type) if tt == t})
        for t in set(m.geom_type.tolist())
    }
    return {
        "total_mass_kg": float(mujoco.mj_getTotalmass(m)),
        "base_mass_kg": float(m.body_mass[sim.base]),
        "nbody": int(m.nbody),
        "njnt": int(m.njnt),
        "nq": int(m.nq),
        "nv": int(m.nv),
        "ngeom": int(m.ngeom),
        "robot_collision_geoms": sim.geom_stats["collision_geoms"],
        "geom_first_size_by_type": radius,
        "joint_order": JOINTS,
        "joint_ranges": ranges,
        "foot_fk_max_error_vs_wary_golden_m": fk_err,
        "standing_feet_base_frame": sim.stand_feet.round(6).tolist(),
        "hfield": {
            "nrow": int(m.hfield_nrow[0]),
            "ncol": int(m.hfield_ncol[0]),
            "size": [float(x) for x in m.hfield_size[0]],
            "height_min_m": float(sim.h.min()),
            "height_max_m": float(sim.h.max()),
            "height_std_m": float(sim.h.std()),
        },
        "option": {
            "timestep": float(m.opt.timestep),
            "integrator": mujoco.mjtIntegrator(m.opt.integrator).name,
            "solver": mujoco.mjtSolver(m.opt.solver).name,
            "cone": mujoco.mjtCone(m.opt.cone).name,
            "iterations": int(m.opt.iterations),
            "ls_iterations": int(m.opt.ls_iterations),
            "tolerance": float(m.opt.tolerance),
            "enableflags": int(m.opt.enableflags),
            "disableflags": int(m.opt.disableflags),
        },
    }


def positions(n):
    """Base xy of n robots: the centre for one, an 8 x 8 grid 2 m apart for 64 (k x k in general)."""
    if n == 1:
        return [(0.0, 0.0)]
    k = int(math.ceil(math.sqrt(n)))
    c = [(-(k - 1) + 2.0 * i) for i in range(k)]
    return [(c[i % k], c[i // k]) for i in range(n)]


def run_config(sim, n_envs, case, args, rng):
    m = sim.m
    xy = positions(n_envs)
    datas = [mujoco.MjData(m) for _ in range(n_envs)]
    for d, (x, y) in zip(datas, xy):
        sim.reset(d, x, y)
    z0 = [d.qpos[2] for d in datas]
    policy_steps = max(1, args.steps // (DECIMATION * n_envs))
    qs = [d.qpos[7:] for d in datas]
    qds = [d.qvel[6:] for d in datas]
    ctrls = [d.ctrl for d in datas]
    xmats = [d.xmat[sim.base] for d in datas]
    tmp = np.empty(12)
    act = sim.actuator_pd
    step = mujoco.mj_step
    falls = [0]
    stats = {"min_upright": 1.0, "min_height_drop_m": 0.0}

    def one_run(targets):
        ncon = 0
        niter = 0
        for p in range(policy_steps):
            for e in range(n_envs):
                d = datas[e]
                tgt = targets[p, e]
                if act:
                    ctrls[e][:] = tgt
                    step(m, d, DECIMATION)
                else:
                    q, qd, c = qs[e], qds[e], ctrls[e]
                    for _ in range(DECIMATION):
                        np.subtract(tgt, q, out=c)
                        c *= KP
                        np.multiply(qd, KD, out=tmp)
                        c -= tmp
                        step(m, d)
                ncon += d.ncon
                niter += d.solver_niter[0]
                up = xmats[e][8]
                drop = z0[e] - d.qpos[2]
                if up < stats["min_upright"]:
                    stats["min_upright"] = float(up)
                if drop > stats["min_height_drop_m"]:
                    stats["min_height_drop_m"] = float(drop)
                if up < 0.5 or drop > 0.35:
                    falls[0] += 1
                    sim.reset(d, *xy[e])
        return ncon / (policy_steps * n_envs), niter / (policy_steps * n_envs)

    def draw():
        if case == "hold":
            return np.broadcast_to(STAND, (policy_steps, n_envs, 12))
        return STAND + rng.uniform(-OFFSET, OFFSET, (policy_steps, n_envs, 12))

    one_run(draw())  # warm-up (and settling for `hold`)
    falls[0] = 0
    stats.update(min_upright=1.0, min_height_drop_m=0.0)
    runs = []
    for _ in range(args.runs):
        targets = draw()
        t0, c0 = time.perf_counter(), time.process_time()
        ncon, niter = one_run(targets)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        nphys = policy_steps * DECIMATION * n_envs
        runs.append(
            {
                "physics_steps": nphys,
                "wall_s": wall,
                "cpu_s": cpu,
                "physics_steps_per_s_wall": nphys / wall,
                "physics_steps_per_s_cpu": nphys / cpu,
                "mean_contacts": ncon,
                "mean_solver_iterations": niter,
            }
        )
    med = {k: statistics.median(r[k] for r in runs) for k in runs[0] if k != "physics_steps"}
    return {
        "envs": n_envs,
        "case": case,
        "runs": runs,
        "median": med,
        "policy_steps_per_s_wall": med["physics_steps_per_s_wall"] / DECIMATION,
        "policy_steps_per_s_cpu": med["physics_steps_per_s_cpu"] / DECIMATION,
        "falls_in_timed_runs": falls[0],
        "min_upright_z_timed": stats["min_upright"],
        "max_base_drop_m_timed": stats["min_height_drop_m"],
        "final_base_height_above_terrain_m": [
            float(d.qpos[2] - height_at(sim.h, d.qpos[0], d.qpos[1])) for d in datas[:4]
        ],
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="runs/mujoco_anymal")
    ap.add_argument("--runs", type=int, default=5, help="timed runs per configuration (median)")
    ap.add_argument("--steps", type=int, default=10_000, help="physics steps per run, over all robots")
    ap.add_argument("--envs", default="1,64", help="robot counts, comma-separated")
    ap.add_argument("--pd", default="python,actuator", help="python (explicit, ctrl) and/or actuator")
    ap.add_argument("--integrators", default="default", help="default and/or MuJoCo names")
    ap.add_argument("--cylinders", action="store_true", help="keep the URDF cylinders (no capsules)")
    args = ap.parse_args()
    os.makedirs(args.out, exist_ok=True)
    envs = [int(x) for x in args.envs.split(",")]
    pds = args.pd.split(",")
    integrators = args.integrators.split(",")
    result = {
        "mujoco": mujoco.__version__,
        "numpy": np.__version__,
        "python": platform.python_version(),
        "machine": platform.machine(),
        "cpu_count": os.cpu_count(),
        "omp_num_threads": os.environ.get("OMP_NUM_THREADS"),
        "loadavg_start": os.getloadavg(),
        "time_start_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "args": vars(args),
        "settings": {"kp": KP, "kd": KD, "tau_max": TAU_MAX, "dt": DT, "decimation": DECIMATION,
                     "random_offset_rad": OFFSET, "stand": STAND.tolist(), "base_height": BASE_HEIGHT},
        "configs": [],
    }
    headline = {}
    rng = np.random.default_rng(args.seed)
    for integ in integrators:
        for pd in pds:
            integrator = None if integ == "default" else getattr(mujoco.mjtIntegrator, f"mjINT_{integ.upper()}")
            sim = Sim(args, pd == "actuator", integrator)
            summ = summary(sim)
            if "model" not in result:
                result["model"] = summ
                print(
                    f"model: {summ['total_mass_kg']:.3f} kg (base {summ['base_mass_kg']:.3f}), nq {summ['nq']}, "
                    f"nv {summ['nv']}, geoms {summ['ngeom']} {summ['robot_collision_geoms']}, foot FK error vs "
                    f"wary {summ['foot_fk_max_error_vs_wary_golden_m']:.1e} m, hfield "
                    f"{summ['hfield']['nrow']}x{summ['hfield']['ncol']} heights "
                    f"[{summ['hfield']['height_min_m']:.3f}, {summ['hfield']['height_max_m']:.3f}] m, "
                    f"{summ['option']['integrator']}/{summ['option']['solver']}/{summ['option']['cone']}",
                    flush=True,
                )
            for n in envs:
                for case in ["hold", "random"]:
                    r = run_config(sim, n, case, args, rng)
                    r.update(integrator=summ["option"]["integrator"], pd=pd)
                    result["configs"].append(r)
                    md = r["median"]
                    print(
                        f"{r['integrator']:<16} pd {pd:<8} envs {n:>2} {case:<6}: "
                        f"{md['physics_steps_per_s_wall']:>8.0f} physics steps/s wall "
                        f"({md['physics_steps_per_s_cpu']:>8.0f} CPU), "
                        f"{r['policy_steps_per_s_wall']:>7.0f} policy steps/s wall "
                        f"({r['policy_steps_per_s_cpu']:>7.0f} CPU); contacts {md['mean_contacts']:.1f}, "
                        f"solver iterations (island 0) {md['mean_solver_iterations']:.1f}, falls {r['falls_in_timed_runs']}, "
                        f"min upright {r['min_upright_z_timed']:.3f}",
                        flush=True,
                    )
                    if integ == integrators[0] and pd == pds[0] and n == envs[0]:
                        headline[case] = r
    result["loadavg_end"] = os.getloadavg()
    with open(os.path.join(args.out, "result.json"), "w") as f:
        json.dump(result, f, indent=1)
    h, rnd = headline["hold"], headline["random"]
    upright = "upright" if h["falls_in_timed_runs"] == 0 and h["min_upright_z_timed"] > 0.9 else "NOT upright"
    print(
        f"mujoco_anymal: MuJoCo {mujoco.__version__}, {h['integrator']}, pd {pds[0]}, envs {envs[0]}: "
        f"hold {h['median']['physics_steps_per_s_wall']:.0f} physics steps/s "
        f"({h['policy_steps_per_s_wall']:.0f} policy steps/s; CPU {h['policy_steps_per_s_cpu']:.0f}), {upright}; "
        f"random targets {rnd['median']['physics_steps_per_s_wall']:.0f} physics steps/s "
        f"({rnd['policy_steps_per_s_wall']:.0f} policy steps/s; CPU {rnd['policy_steps_per_s_cpu']:.0f}, "
        f"{rnd['falls_in_timed_runs']} falls); medians of {args.runs} runs, load "
        f"{result['loadavg_start'][0]:.2f}, {os.path.join(args.out, 'result.json')}"
    )


if __name__ == "__main__":
    main()
