"""Conveyor (PAPERS.md Source 004): grasp an object that rides a moving belt through a grasp region.

Scene (world frame, SPEC §2; the table stays, the scene hook only adds):
- **belt**: one long box body ``conveyor_belt`` (``BELT_LENGTH`` 2.07 m × 0.24 m × 2 cm) on a slide
  joint along +x, its top surface at ``BELT_TOP`` = 3 cm above the table top (bottom 1 cm above
  it, so belt and table never touch). It is driven by a velocity servo
  F = kv·(v* − ẋ_belt) with kv = ``BELT_KV`` 10⁴ N·s/m on a 50 kg belt (time constant 5 ms): the
  −kv·ẋ part is the joint's damping (integrated implicitly), the kv·v* part a constant-force
  actuator ``conveyor_belt_drive`` whose bias the environment sets at every reset. That actuator
  is not part of the action space. A 3 N push on the belt changes its speed by 0.3 mm/s.
  At reset it reaches 1.27 m upstream of the region's entry edge (the top-speed travel in 14.1 s
  plus 0.1 m) and 0.1 m past its exit edge, so after 14 s at the top speed it still spans the
  whole region.
- The object is carried **by contact**: belt friction (``BELT_FRICTION`` μ = 1.2; MuJoCo takes the
  larger of the two geoms' coefficients) with the solver's no-slip pass. Nothing sets the object's
  pose or velocity after reset.
- **grasp region** (Source 004's P, 0.7 m × 0.3 m, the grey area of its Fig. 2): x ∈ [−0.35, 0.35],
  y ∈ [−0.15, 0.15], centred on the table centre; a visual-only grey rectangle on the belt.
  The robots stand on −y (Adroit's arm base, the Panda's base at y = −0.55).

Episode: the belt speed is drawn at every ``reset`` from U[0.05, 0.083] m/s (Source 004: 3–5 m/min)
with the environment's ``np_random`` (``reset(seed=s)`` is reproducible bit for bit;
``options={"belt_speed": v}`` forces a speed). That speed is the task's whole start distribution:
the seeded start modes of `dexbench.tasks.starts` do not apply (``start`` is ``"nominal"``). The
object is placed on the belt with its origin at the region's entry edge (x = −0.35, y = 0, z = belt
top + rest height), upright, its longer horizontal side along the belt (`start_quat`), tilted onto
the facet it comes to rest on when set down upright (`rest_tilt`: identity for an object stable
upright); during the 0.1 s settle of `DexEnv` the belt already runs, so at t = 0 the object rides
at the belt speed, ≤ 8 mm past the edge.
14 s = 560 control steps (Source 004's T); at 0.05 m/s the object needs those 14 s to cross the
region.

Termination (failure), checked after every step; no off-track rule (``failure_distance = inf``):
- ``arm_belt_contact``: a robot geom that is not a finger (link group −1 = arm links, 0 = palm /
  Panda hand) touches the belt. Fingers and gripper pads may touch it (*choice*; Source 004 forbids
  any belt contact, the task statement allows the fingers);
- ``object_left_region``: the object's origin passes the region's exit edge (x > 0.35) while it
  is not grasped; ``object_off_belt``: not grasped and its origin is outside the belt's width
  (|y| > 0.12 m) or below the belt top (it fell). "Grasped" here = thumb + another finger touch
  the object and the object does not touch the belt.
Success and metrics: `dexbench.metrics.conveyor` (held within 2 cm of the gripper point at the
end, no arm-link–object contact before the grasp). ``info["is_success"]``: the same test on the
episode so far (held now, no arm-link contact before the first held frame, no failure). Default
reward ``conveyor``.

Reference (`conveyor_reference`): the object riding the belt at the nominal mid speed
``NOMINAL_SPEED`` (0.0665 m/s) for 561 frames, the robot holding ``home_qpos`` (keypoints by
forward kinematics); ``pregrasp_step`` = T − 1 (the reference never grasps: it is a belt track,
not a demonstration). `ConveyorHooks` rebuilds the episode's object track at every reset from the
settled start and the drawn speed, so ``info["ref_object_pos"]``, the observation's
``object_to_next_ref`` and the goal (the track's last point) follow the belt motion actually
drawn. Policies: in ``action_mode="residual"`` a zero action holds the home pose.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import mujoco
import numpy as np
import trimesh

from dexbench.assets.scene import build_scene
from dexbench.metrics.conveyor import HOLD_RADIUS, LIFT_MIN, conveyor_metrics, gripper_point, held
from dexbench.metrics.layout import grasp_contact
from dexbench.references.reference import Reference
from dexbench.rewards.conveyor import EPISODE_STEPS
from dexbench.tasks.family import EpisodeRecord, Family, FamilyHooks
from dexbench.timing import CONTROL_DT

SPEED_RANGE = (0.05, 0.083)  # m/s, Source 004: 3–5 m/min [D]
NOMINAL_SPEED = 0.5 * (SPEED_RANGE[0] + SPEED_RANGE[1])  # m/s, the reference track
EPISODE_S = 14.0  # s, Source 004's T [V]
assert EPISODE_STEPS == round(EPISODE_S / CONTROL_DT)
REGION_CENTER = (0.0, 0.0)  # m, table centre
REGION_HALF = (0.35, 0.15)  # m, Source 004's P = 0.7 m × 0.3 m [V]
REGION_X0, REGION_X1 = REGION_CENTER[0] - REGION_HALF[0], REGION_CENTER[0] + REGION_HALF[0]
BELT_Y = REGION_CENTER[1]
BELT_TOP = 0.03  # m above the table top, *choice*
BELT_THICKNESS = 0.02  # m, *choice*
BELT_HALF_WIDTH = 0.12  # m, *choice*: inside the region's 0.15
BELT_MARGIN = 0.10  # m of belt beyond the region at both ends, *choice*
SETTLE_S = 0.1  # s, DexEnv's settle (40 physics steps) during which the belt already runs
#: Belt travel over an episode at the top speed (settle included).
BELT_TRAVEL = SPEED_RANGE[1] * (EPISODE_S + SETTLE_S)
BELT_X0 = REGION_X0 - BELT_TRAVEL - BELT_MARGIN  # upstream end at reset (m)
BELT_X1 = REGION_X1 + BELT_MARGIN  # downstream end at reset (m)
BELT_LENGTH = BELT_X1 - BELT_X0  # ≈ 2.07 m
BELT_MASS = 50.0  # kg, *choice*
BELT_KV = 1.0e4  # N·s/m, velocity-servo gain, *choice*
BELT_FRICTION = (1.2, 0.005, 0.0001)  # sliding, torsional, rolling, *choice*
START_X = REGION_X0  # m, the object's origin starts at the region's entry edge
STRIPE_SPACING = 0.15  # m, visual stripes that show the belt moving
BELT_BODY, BELT_JOINT, BELT_GEOM = "conveyor_belt", "conveyor_belt_slide", "conveyor_belt"
BELT_ACTUATOR = "conveyor_belt_drive"
REGION_GEOM = "conveyor_region"

FAILURES = ("arm_belt_contact", "object_left_region", "object_off_belt")


# ---------------------------------------------------------------------------- scene
def conveyor_scene(spec: mujoco.MjSpec) -> None:
    """Add the belt (body, slide joint, drive) and the grasp-region marker to ``spec``."""
    centre_x = 0.5 * (BELT_X0 + BELT_X1)
    belt = spec.worldbody.add_body(name=BELT_BODY, pos=[centre_x, BELT_Y, BELT_TOP - BELT_THICKNESS / 2])
    belt.add_joint(name=BELT_JOINT, type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[1.0, 0.0, 0.0],
                   damping=BELT_KV, armature=0.0, frictionloss=0.0, stiffness=0.0,
                   limited=mujoco.mjtLimited.mjLIMITED_FALSE)
    belt.add_geom(
        name=BELT_GEOM, type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[BELT_LENGTH / 2, BELT_HALF_WIDTH, BELT_THICKNESS / 2], mass=BELT_MASS,
        friction=list(BELT_FRICTION), condim=3, contype=1, conaffinity=1, margin=0.0, gap=0.0,
        solref=[0.02, 1.0], solimp=[0.9, 0.95, 0.001, 0.5, 2.0], group=0,
        rgba=[0.15, 0.15, 0.17, 1.0],
    )
    n_stripes = int(BELT_LENGTH / STRIPE_SPACING)
    for i in range(n_stripes):
        x = -BELT_LENGTH / 2 + (i + 0.5) * STRIPE_SPACING
        belt.add_geom(
            name=f"conveyor_stripe{i}", type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[0.006, BELT_HALF_WIDTH, 0.0005], pos=[x, 0.0, BELT_THICKNESS / 2],
            contype=0, conaffinity=0, group=1, density=0, rgba=[0.35, 0.35, 0.38, 1.0],
        )
    # The belt never moves vertically: skip its collision tests with the table and floor.
    spec.add_exclude(bodyname1="world", bodyname2=BELT_BODY)
    act = spec.add_actuator(name=BELT_ACTUATOR, target=BELT_JOINT, trntype=mujoco.mjtTrn.mjTRN_JOINT)
    act.gaintype = mujoco.mjtGain.mjGAIN_FIXED
    act.gainprm[0] = 1.0  # ctrl stays 0: the drive force is the bias kv·v*, set per episode
    act.biastype = mujoco.mjtBias.mjBIAS_AFFINE
    act.biasprm[:3] = [BELT_KV * NOMINAL_SPEED, 0.0, 0.0]
    act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
    act.ctrlrange = [-1.0, 1.0]
    spec.worldbody.add_geom(
        name=REGION_GEOM, type=mujoco.mjtGeom.mjGEOM_BOX, size=[*REGION_HALF, 0.0005],
        pos=[*REGION_CENTER, BELT_TOP + 0.0012], contype=0, conaffinity=0, group=2, density=0,
        rgba=[0.6, 0.6, 0.6, 0.25],
    )


# ---------------------------------------------------------------------------- reference
_HOME_CACHE: dict[tuple[str, int], tuple[np.ndarray, np.ndarray]] = {}


def _home(hand) -> tuple[np.ndarray, np.ndarray]:
    """The hand's home joint vector (clipped to its limits) and its keypoints (M, 3)."""
    key = (hand.name, hand.version)
    if key in _HOME_CACHE:
        return _HOME_CACHE[key]
    model, index = build_scene(hand, [])
    q = np.asarray(hand.home_qpos, dtype=float)
    jnt = [model.joint(j).id for j in hand.joints]
    lo, hi = model.jnt_range[jnt, 0], model.jnt_range[jnt, 1]
    limited = model.jnt_limited[jnt].astype(bool)
    q = np.where(limited, np.clip(q, lo, hi), q)
    data = mujoco.MjData(model)
    data.qpos[index.robot_qpos] = q
    mujoco.mj_kinematics(model, data)
    _HOME_CACHE[key] = q, data.site_xpos[index.keypoint_site].copy()
    return _HOME_CACHE[key]


def belt_track(start: np.ndarray, speed: float, n_frames: int, dt: float = CONTROL_DT) -> np.ndarray:
    """(n_frames, 3) positions of a point riding the belt from ``start`` at ``speed`` (m/s)."""
    t = np.arange(n_frames, dtype=float) * dt
    out = np.repeat(np.asarray(start, dtype=float)[None], n_frames, axis=0)
    out[:, 0] += speed * t
    return out


def start_quat(asset) -> np.ndarray:
    """Upright, with the object's longer horizontal side along the belt (x): identity, or 90° about
    z when the object frame is longer in y. Lengthwise the object resists tipping at the start,
    and its narrow side faces a gripper that closes across the belt."""
    sx, sy, _ = asset.info.size_m
    if sy > sx:
        return np.array([math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4)])
    return np.array([1.0, 0.0, 0.0, 0.0])


def rest_tilt(asset) -> tuple[np.ndarray, float]:
    """How ``asset``, set down upright on a flat surface, comes to rest: the tilt (w, x, y, z; a
    rotation about a horizontal axis, applied in the object frame before `start_quat`'s yaw) and
    the height of its origin above the surface then (m).

    Quasi-static toppling on the convex hull of the collision pieces (what touches the belt)
    about their centre of mass (uniform density, as the scene's inertia): start on the hull facet
    straight below the centre of mass and roll over the edge its projection lies beyond until it
    projects inside the facet. An object stable upright (that facet is horizontal) gets the
    identity and ``asset.rest_height``; a tilted one is lowered by what the tilt lowers its hull.
    Measured (procedural meshes): the banana rests 14.0° tilted, the large marker 3.4°, the others
    upright. Set down upright, the banana rolled through the whole 0.1 s settle and its origin
    still ran 6.7 % slower than the 0.05 m/s belt over the first control step (0.11 % from its
    rest tilt).
    """
    pieces = [trimesh.load(str(p), force="mesh") for p in asset.collision_meshes]
    com = np.asarray(trimesh.util.concatenate(pieces).center_mass, dtype=float)
    hull = trimesh.convex.convex_hull(np.vstack([p.vertices for p in pieces]))
    tri, normal, faces = hull.triangles, hull.face_normals, hull.faces
    down = -normal[:, 2]  # cosine between each outward facet normal and straight down
    dist = np.einsum("ij,ij->i", normal, tri[:, 0] - com)  # centre of mass to each facet plane
    f = int(np.argmin(np.where(down > 1e-12, dist / np.where(down > 1e-12, down, 1.0), np.inf)))
    across = {}  # (facet, lower vertex, higher vertex) of an edge -> the facet across it
    for (a, b), edge in zip(hull.face_adjacency.tolist(), hull.face_adjacency_edges.tolist(),
                            strict=True):
        u, v = sorted(edge)
        across[a, u, v], across[b, u, v] = b, a
    seen = set()
    while f not in seen:  # (a revisit can only be a walk across coplanar facets: stop there)
        seen.add(f)
        n = normal[f]
        proj = com - float(n @ (com - tri[f, 0])) * n
        bary = trimesh.triangles.points_to_barycentric(tri[f][None], proj[None])[0]
        i = int(np.argmin(bary))
        if bary[i] >= -1e-9:
            break
        u, v = sorted(int(faces[f][j]) for j in range(3) if j != i)
        f = across[f, u, v]
    nx, ny, nz = (float(c) for c in normal[f])
    s = math.hypot(nx, ny)
    if s < 1e-9:  # a horizontal facet: stable upright
        return np.array([1.0, 0.0, 0.0, 0.0]), float(asset.rest_height)
    half = 0.5 * math.atan2(s, -nz)  # rotate the facet normal onto straight down, about n × −z
    tilt = np.array([math.cos(half), -math.sin(half) * ny / s, math.sin(half) * nx / s, 0.0])
    verts = np.asarray(hull.vertices)
    drop = float((verts @ normal[f]).max()) + float(verts[:, 2].min())
    return tilt, float(asset.rest_height) + drop


def conveyor_reference(base: Reference, objects: tuple, hand) -> tuple[Reference, tuple]:
    """The Conveyor reference for the first object of ``base`` and ``hand`` (see module doc)."""
    asset = objects[0]
    n = EPISODE_STEPS + 1
    tilt, height = rest_tilt(asset)
    start = np.array([START_X, BELT_Y, BELT_TOP + height])
    pos = belt_track(start, NOMINAL_SPEED, n)[:, None]
    q0 = np.empty(4)
    mujoco.mju_mulQuat(q0, start_quat(asset), tilt)
    quat = np.tile(q0, (n, 1, 1))
    q, kp = _home(hand)
    ref = Reference(
        object_ids=(base.object_ids[0],),
        object_pos=pos,
        object_quat=quat,
        fps=1.0 / CONTROL_DT,
        robot_qpos={hand.name: np.tile(q, (n, 1))},
        robot_keypoints={hand.name: np.tile(kp, (n, 1, 1))},
        pregrasp_step=n - 1,
        meta={"source": "conveyor", "name": base.meta.get("name", "builtin"),
              "belt_speed": NOMINAL_SPEED,
              "notes": "object riding the belt at the nominal speed; robot holds home_qpos. "
                       "The Conveyor hooks rebuild the object track from each episode's drawn speed."},
    )
    return ref, (asset,)


# ---------------------------------------------------------------------------- family hooks
@dataclass(frozen=True)
class ConveyorConfig:
    """The constants that define a Conveyor task (hashed into its fingerprint)."""

    speed_range_m_s: tuple[float, float] = SPEED_RANGE
    nominal_speed_m_s: float = NOMINAL_SPEED
    episode_s: float = EPISODE_S
    region_center_m: tuple[float, float] = REGION_CENTER
    region_half_m: tuple[float, float] = REGION_HALF
    belt_top_m: float = BELT_TOP
    belt_half_width_m: float = BELT_HALF_WIDTH
    belt_kv: float = BELT_KV
    belt_friction: tuple[float, float, float] = BELT_FRICTION
    hold_radius_m: float = HOLD_RADIUS
    lift_min_m: float = LIFT_MIN
    failures: tuple[str, ...] = FAILURES


# geom codes for the contact table
_OTHER, _ARM, _HAND, _FINGER, _BELT, _OBJECT = range(6)
_F_ARM_BELT, _F_FINGER_BELT, _F_ARM_OBJECT, _F_OBJECT_BELT = 1, 2, 4, 8
_PAIR = [[0] * 6 for _ in range(6)]
for _a, _b, _f in ((_ARM, _BELT, _F_ARM_BELT), (_HAND, _BELT, _F_ARM_BELT),
                   (_FINGER, _BELT, _F_FINGER_BELT), (_ARM, _OBJECT, _F_ARM_OBJECT),
                   (_OBJECT, _BELT, _F_OBJECT_BELT)):
    _PAIR[_a][_b] = _PAIR[_b][_a] = _f
_FLAGS = (("arm_belt_contact", _F_ARM_BELT), ("arm_object_contact", _F_ARM_OBJECT),
          ("finger_belt_contact", _F_FINGER_BELT), ("object_belt_contact", _F_OBJECT_BELT))


def conveyor_failure(state) -> np.ndarray | str | None:
    """Why a Conveyor episode fails at this step (one of `FAILURES`), or None (module doc).
    Reads the step state's ``extra`` contact flags; on a batch of states (leading (B,) axes)
    returns a (B,) array of reasons ("" for none)."""
    x = state.extra
    pos = np.asarray(state.objects_pos)[..., 0, :]
    fc = np.asarray(state.finger_contact)
    grasped = grasp_contact(fc) & ~np.asarray(x["object_belt_contact"])
    off = (np.abs(pos[..., 1] - BELT_Y) > BELT_HALF_WIDTH) | (pos[..., 2] < BELT_TOP)
    reason = np.where(np.asarray(x["arm_belt_contact"]), FAILURES[0],
                      np.where(grasped, "", np.where(pos[..., 0] > REGION_X1, FAILURES[1],
                                                     np.where(off, FAILURES[2], ""))))
    if reason.ndim:
        return reason
    return str(reason) or None


class ConveyorHooks(FamilyHooks):
    """A driven belt: the episode's speed, the object's belt track, belt contacts, the Conveyor
    failures (no off-track rule: the belt carries the object) and its ``info`` entries."""

    own_start = "the belt speed"  # the whole start distribution

    def __init__(self, env) -> None:
        super().__init__(env)
        m = env.model
        self.failure_distance = math.inf
        self.belt_actuator = int(m.actuator(BELT_ACTUATOR).id)
        belt_joint = m.joint(BELT_JOINT).id
        self.belt_dof = int(m.jnt_dofadr[belt_joint])
        self.belt_geom = int(m.geom(BELT_GEOM).id)
        self._geom_code = self._geom_codes().tolist()
        self.set_belt_speed(NOMINAL_SPEED)

    def _geom_codes(self) -> np.ndarray:
        env = self.env
        m, idx = env.model, env.index
        roots = {m.body(name).id for name in (env.hand.root_body, *env.hand.extra_roots)}
        robot = np.zeros(m.nbody, dtype=bool)
        for b in range(1, m.nbody):  # parents come before children in MuJoCo's body order
            robot[b] = b in roots or robot[m.body_parentid[b]]
        code = np.full(m.ngeom, _OTHER, dtype=np.int64)
        on_robot = robot[m.geom_bodyid]
        link = idx.geom_link
        code[on_robot & (link < 0)] = _ARM
        code[on_robot & (link == 0)] = _HAND
        code[on_robot & (link > 0)] = _FINGER
        code[idx.geom_object == 0] = _OBJECT
        code[self.belt_geom] = _BELT
        collides = (m.geom_contype != 0) | (m.geom_conaffinity != 0)
        code[~collides] = _OTHER
        return code

    def set_belt_speed(self, speed: float) -> None:
        """Drive the belt at ``speed`` (m/s): the drive's bias kv·v*."""
        self.env.model.actuator_biasprm[self.belt_actuator, 0] = BELT_KV * speed

    def init_episode(self, rng, options) -> dict:
        """Draw the belt speed, U(`SPEED_RANGE`) m/s; ``options={"belt_speed": v}`` forces it."""
        speed = float(rng.uniform(*SPEED_RANGE))
        if options is not None and "belt_speed" in options:
            speed = float(options["belt_speed"])
            if not (math.isfinite(speed) and speed >= 0.0):
                raise ValueError(f"belt_speed={speed!r}: give a speed >= 0 in m/s")
        self.set_belt_speed(speed)
        return {"belt_speed": speed}

    def episode_reference(self, ep):
        """The settled object's belt track at the drawn speed; its last point is the goal."""
        env = self.env
        layout = env.state_layout
        start = env.data.qpos[layout.object_pos_qpos[0]].copy()
        quat = env.data.qpos[layout.object_quat_qpos[0]].copy()
        pos, oquat, goal = ep.object_pos.copy(), ep.object_quat.copy(), ep.goal.copy()
        pos[:, 0] = belt_track(start, env.episode_params["belt_speed"], len(pos), env.control_dt)
        oquat[:, 0] = quat
        goal[0] = pos[-1, 0]
        return replace(ep, object_pos=pos, object_quat=oquat, goal=goal)

    def extra_state(self) -> dict:
        """Belt contacts (bool flags), the drawn belt speed and the measured belt velocity (m/s)."""
        d = self.env.data
        flags = 0
        n = d.ncon
        if n:
            code, pair = self._geom_code, _PAIR
            for g1, g2 in d.contact.geom[:n].tolist():
                flags |= pair[code[g1]][code[g2]]
        out = {name: bool(flags & bit) for name, bit in _FLAGS}
        out["belt_speed"] = float(self.env.episode_params.get("belt_speed", NOMINAL_SPEED))
        out["belt_velocity"] = float(d.qvel[self.belt_dof])
        return out

    def failure(self, state) -> str | None:
        return conveyor_failure(state)

    def step_info(self, state) -> dict:
        """The extra state, the gripper point and whether the object is held now."""
        tips = state.keypoint_layout().tips
        grip = gripper_point(state.keypoints[tips])
        is_held = bool(held(state.object_pos[None], grip[None], np.array([state.object_lift]),
                            state.finger_contact[None])[0])
        return {**state.extra, "gripper_pos": grip, "object_held": is_held}


def conveyor_episode_metrics(rec: EpisodeRecord) -> dict[str, float]:
    """`dexbench.metrics.conveyor.conveyor_metrics` of an episode plus its belt speed."""
    n = len(rec.object_pos)
    arm = rec.extra.get("arm_object_contact")
    out = conveyor_metrics(
        rec.object_pos[:, 0], rec.keypoints[:, rec.layout.tips], float(rec.start_object_pos[0, 2]),
        rec.finger_contact, np.zeros(n, dtype=bool) if arm is None else arm, rec.failed,
        getattr(rec, "dt", CONTROL_DT),
    )
    out["belt_speed"] = float(rec.params.get("belt_speed", float("nan")))
    return out


CONVEYOR = Family(
    name="Conveyor",
    goal_text="grasp the object riding the belt (0.05-0.083 m/s) inside the 0.7 x 0.3 m region "
    "within 14 s, without touching the belt with the arm or the object with an arm link",
    success_text="at the end the object is held: its origin within 2 cm of the gripper point "
    "(thumb-fingers midpoint), lifted >= 1 cm, thumb + another finger in contact; no arm-link "
    "contact with the object before the grasp; no failure (arm on the belt, object lost)",
    default_reward="conveyor",
    metrics=conveyor_episode_metrics,
    success_key="conveyor_success",
    scene=conveyor_scene,
    hooks=ConveyorHooks,
    passive_actuators=(BELT_ACTUATOR,),
    make_reference=conveyor_reference,
    config=ConveyorConfig(),
)
