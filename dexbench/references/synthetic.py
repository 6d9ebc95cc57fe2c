"""The built-in synthetic demonstrator: one physically consistent Relocate reference per object.

A reference is generated deterministically on this machine (no data needed):
1. the object rests upright at ``START_XY`` (yawed by the grasp's ``yaw``);
2. a scripted Adroit joint trajectory: approach from above (``APPROACH`` frames), close the
   fingers (``CLOSE``), lift and carry to a goal 15–30 cm away (``CARRY``), hold (``HOLD``);
   the palm follows straight lines (inverse kinematics of the arm slides, palm facing down);
3. that joint trajectory is *played* in DexBench's own physics (`played_motion`: the start and
   control steps of `dexbench.assets.play`, which `DexEnv` runs too), exactly as the ``replay``
   baseline plays it, and the object motion the physics produced becomes the reference's object
   trajectory. So ``replay`` reproduces the reference (bit for bit: physics is deterministic).

The grasp of each object (palm offset, finger and thumb closure, yaw) comes from a small
sampling search (`search_grasp`, ``python -m dexbench.references.synthetic --search``) whose
result is committed as ``builtin_grasps.json``; objects missing there use `DEFAULT_GRASP`.
Generated references are cached on disk (keyed by generator version and grasp parameters).
"""

from __future__ import annotations

import functools
import json
import math
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import mujoco
import numpy as np

from dexbench.assets import play
from dexbench.assets.actuation import ActuatorMap
from dexbench.geometry import yaw_quat
from dexbench.references.reference import Reference
from dexbench.timing import FPS, N_SUBSTEPS

GENERATOR_VERSION = 2
MIN_CARRY = 0.8  # fraction of the intended carry a played grasp must achieve to count as physical
START_XY = (0.0, 0.0)  # m, object start on the table (the Adroit relocate start)
APPROACH, CLOSE, CARRY, HOLD = 16, 14, 40, 14  # frames
APPROACH_HEIGHT = 0.12  # m, palm starts this far above its grasp pose
GRASPS_FILE = Path(__file__).with_name("builtin_grasps.json")

#: Finger joint targets per unit closure (rad): MCP flexion, PIP, DIP per finger (Adroit J2, J1, J0).
_FINGER_FLEX = (1.2, 1.1, 0.9)
_FINGERS = ("FF", "MF", "RF", "LF")


@dataclass(frozen=True)
class GraspParams:
    """A top-down grasp: palm offset (m) from the object's top centre, closures in [0, 1].

    ``dx``/``dy``/``dz``: palm-origin offset from the point above the object centre at its top.
    ``close``: finger flexion; ``thumb_*``: THJ4 (opposition), THJ3, THJ1, THJ0 targets (rad).
    ``yaw``: object yaw (rad) at the start; ``goal_angle``: direction of the carry (rad).
    """

    dx: float = 0.0
    dy: float = -0.11
    dz: float = -0.01
    close: float = 0.8
    thumb_rot: float = 0.9
    thumb_flex: float = 1.0
    thumb_mid: float = 0.3
    thumb_tip: float = -0.4
    yaw: float = 0.0
    goal_angle: float = 0.0


DEFAULT_GRASP = GraspParams()
GOAL_OFFSET = (0.14, 0.16)  # m: horizontal carry distance, lift height → 21 cm from start


def goal_offset(angle: float) -> np.ndarray:
    """The carry (m) from the start to the goal: 14 cm horizontally along ``angle``, up 16 cm."""
    r, h = GOAL_OFFSET
    return np.array([r * math.cos(angle), r * math.sin(angle), h])


def load_grasps() -> dict[str, GraspParams]:
    """The committed per-object grasp table (empty if absent)."""
    if not GRASPS_FILE.is_file():
        return {}
    raw = json.loads(GRASPS_FILE.read_text())
    return {name: GraspParams(**vals["params"]) for name, vals in raw.items()}


def _smooth(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def _hand_pose(close: float, p: GraspParams) -> dict[str, float]:
    q = {}
    for f in _FINGERS:
        for j, flex in zip((2, 1, 0), _FINGER_FLEX, strict=True):
            q[f"{f}J{j}"] = close * flex
    q["THJ4"] = p.thumb_rot
    q["THJ3"] = close * p.thumb_flex
    q["THJ1"] = close * p.thumb_mid
    q["THJ0"] = close * p.thumb_tip
    return q


class _ArmIK:
    """Palm position (world, m) → arm slide joints, palm facing down (arm hinges at 0)."""

    def __init__(self, model: mujoco.MjModel, joints: tuple[str, ...], palm_site: int) -> None:
        self.model, self.joints, self.site = model, joints, palm_site
        self.adr = np.array([model.jnt_qposadr[model.joint(j).id] for j in joints[:3]])
        data = mujoco.MjData(model)
        mujoco.mj_kinematics(model, data)
        self.p0 = data.site_xpos[palm_site].copy()
        cols = []
        for i in range(3):
            data.qpos[:] = 0.0
            data.qpos[self.adr[i]] = 1.0
            mujoco.mj_kinematics(model, data)
            cols.append(data.site_xpos[palm_site] - self.p0)
        self.J = np.array(cols).T  # palm displacement per unit slide

    def slides(self, palm: np.ndarray) -> np.ndarray:
        return np.linalg.solve(self.J, palm - self.p0)


def scripted_qpos(model: mujoco.MjModel, hand, palm_site: int, top: np.ndarray,
                  p: GraspParams) -> tuple[np.ndarray, int]:
    """The demonstrator's joint trajectory (T, nq) and its pre-grasp step."""
    ik = _ArmIK(model, hand.joints, palm_site)
    T = APPROACH + CLOSE + CARRY + HOLD
    grasp = top + np.array([p.dx, p.dy, p.dz])
    above = grasp + np.array([0.0, 0.0, APPROACH_HEIGHT])
    carry = goal_offset(p.goal_angle)
    t = np.arange(T, dtype=float)
    s_app = _smooth(t / (APPROACH - 1))
    s_close = _smooth((t - APPROACH) / CLOSE)
    s_carry = _smooth((t - APPROACH - CLOSE) / CARRY)
    palm = above + s_app[:, None] * (grasp - above) + s_carry[:, None] * carry
    open_pose = _hand_pose(0.0, p)
    closed = _hand_pose(p.close, p)
    qpos = np.zeros((T, hand.nq))
    col = {j: i for i, j in enumerate(hand.joints)}
    for f in range(T):
        qpos[f, :3] = ik.slides(palm[f])
        for name, v0 in open_pose.items():
            qpos[f, col[name]] = v0 + s_close[f] * (closed[name] - v0)
    return qpos, APPROACH - 1


def _keypoints(model: mujoco.MjModel, qadr: np.ndarray, sites: np.ndarray,
               qpos: np.ndarray) -> np.ndarray:
    data = mujoco.MjData(model)
    out = np.zeros((len(qpos), len(sites), 3))
    for f, q in enumerate(qpos):
        data.qpos[qadr] = q
        mujoco.mj_kinematics(model, data)
        out[f] = data.site_xpos[sites]
    return out


def _scene(object_short: str, mesh: str):
    """The demonstrator's scene: the Adroit and the object (model, `SceneIndex`, hand, asset)."""
    from dexbench.assets.hands import get_hand
    from dexbench.assets.objects import load_object
    from dexbench.assets.scene import build_scene

    hand = get_hand("adroit")
    asset = load_object(object_short, mesh=mesh)
    model, index = build_scene(hand, [asset])
    return model, index, hand, asset


def played_motion(model: mujoco.MjModel, index, qpos: np.ndarray, start: np.ndarray,
                  quat: np.ndarray, what: str) -> tuple[np.ndarray, np.ndarray]:
    """Play the joint trajectory ``qpos`` (T, nq) from the object resting at ``start``/``quat``,
    as `DexEnv`'s ``replay`` plays a reference from its nominal start (`dexbench.assets.play`:
    the start hold and settling, then frame k's float32 replay action at control step k).
    Returns the object's positions (T, 3) and wxyz quaternions (T, 4): ``start``/``quat`` at frame
    0 (the reference's start, not the settled pose), then after each step. A physics blow-up
    raises RuntimeError naming ``what``."""
    T = len(qpos)
    amap = ActuatorMap(model, index.robot_qpos, index.robot_dof, index.actuators)
    actions = amap.actions(amap.tracking(qpos, model.opt.timestep * N_SUBSTEPS,
                                         np.arange(T) == T - 1))
    start_qpos = play.clip_to_ranges(model, index.robot_dof, qpos[0])
    play.route_mujoco_warnings()
    data = mujoco.MjData(model)
    data.qpos[index.robot_qpos] = start_qpos
    data.ctrl[index.actuators] = amap.static(start_qpos)  # hold the start pose while it settles
    a = index.object_qpos[0]
    data.qpos[a : a + 3], data.qpos[a + 3 : a + 7] = start, quat
    play.settle(model, data, index, start_qpos)
    state = np.empty(mujoco.mj_stateSize(model, mujoco.mjtState.mjSTATE_INTEGRATION))
    mujoco.mj_getState(model, data, state, mujoco.mjtState.mjSTATE_INTEGRATION)
    mujoco.mj_resetData(model, data)  # as `DexEnv.reset` restores its start state
    mujoco.mj_setState(model, data, state, mujoco.mjtState.mjSTATE_INTEGRATION)
    mujoco.mj_forward(model, data)
    pos, rot = [start], [quat]
    for k in range(1, T):
        act = np.minimum(np.maximum(actions[k].astype(np.float64), -1.0), 1.0)  # as `DexEnv.step`
        data.ctrl[index.actuators] = amap.controls(act)
        warnings = data.warning.number[play.BAD_STATE].tolist()
        mujoco.mj_step(model, data, nstep=N_SUBSTEPS)
        if data.warning.number[play.BAD_STATE].tolist() != warnings:
            raise RuntimeError(f"{what}: {play.unstable(k)}")
        pos.append(data.qpos[a : a + 3].copy())
        rot.append(data.qpos[a + 3 : a + 7].copy())
    return np.array(pos), np.array(rot)


def _rigid_with_palm(start: np.ndarray, palm: np.ndarray) -> np.ndarray:
    """The ideal object positions (T, 3): at ``start``, then rigid with the palm (T, 3) from the
    end of the closing phase."""
    grasped = APPROACH + CLOSE - 1
    pos = np.repeat(start[None], len(palm), 0)
    pos[grasped:] += palm[grasped:] - palm[grasped]
    return pos


def demonstrate(object_short: str, p: GraspParams, physical_only: bool = False,
                mesh: str = "procedural") -> Reference:
    """Generate the reference of ``object_short`` with grasp ``p`` (runs the physics once).

    When the played grasp does not carry the object at least ``MIN_CARRY`` of the intended way
    (some real meshes slip), the object motion is replaced by the ideal one — rigid with the palm
    from the end of the closing phase — and ``meta["physical"]`` is False: the task stays
    meaningful, though ``replay`` no longer reproduces it. ``physical_only`` keeps the recorded
    motion (the grasp search scores that). ``mesh``: the object mesh kind (see `load_object`).
    """
    model, index, hand, asset = _scene(object_short, mesh)
    start = np.array([START_XY[0], START_XY[1], asset.rest_height + 1e-4])
    quat = yaw_quat(p.yaw)
    top = np.array([START_XY[0], START_XY[1], _top_height(asset)])
    qpos, pregrasp = scripted_qpos(model, hand, index.keypoint_site[0], top, p)
    keypoints = _keypoints(model, index.robot_qpos, index.keypoint_site, qpos)
    pos, rot = played_motion(model, index, qpos, start, quat, f"synthetic {object_short}")
    physical = physical_only or float(np.linalg.norm(pos[-1] - pos[0])) >= MIN_CARRY * float(
        np.linalg.norm(goal_offset(p.goal_angle)))
    notes = "scripted top-down grasp played in DexBench physics; object motion recorded"
    if not physical:
        pos, rot = _rigid_with_palm(start, keypoints[:, 0]), np.repeat(quat[None], len(qpos), 0)
        notes = ("scripted top-down grasp; the played grasp slipped on this mesh, so the object "
                 "follows the palm rigidly from the end of the closing phase (kinematic)")
    return Reference(
        object_ids=(asset.id,), object_pos=pos[:, None], object_quat=rot[:, None], fps=FPS,
        robot_qpos={"adroit": qpos}, robot_keypoints={"adroit": keypoints},
        pregrasp_step=pregrasp,
        meta={
            "source": "builtin", "generator_version": GENERATOR_VERSION, "object": object_short,
            "grasp": asdict(p), "license": "MIT (DexBench)", "original_fps": FPS,
            "physical": bool(physical), "notes": notes,
        },
    ).validate(f"builtin:{object_short}")


def _top_height(asset) -> float:
    """z (m) of the object's top when it rests upright."""
    return asset.rest_height + asset.info.bounds_m[1][2]


def grasp_for(object_short: str, mesh_source: str) -> GraspParams:
    """The committed grasp for an object and mesh source (``procedural`` / ``ycb``).

    Table keys are ``<object>`` (searched on the procedural mesh) or ``<object>:<source>``.
    """
    table = load_grasps()
    return table.get(f"{object_short}:{mesh_source}", table.get(object_short, DEFAULT_GRASP))


def reference_key(object_short: str, params: GraspParams, asset) -> dict:
    """What a built-in reference is made from: generator, hand, env and scene versions, the
    object asset and the grasp (no library versions: the shipped data is keyed by this)."""
    from dexbench.assets.hands import get_hand
    from dexbench.assets.scene import SCENE_VERSION

    return {"kind": "builtin_reference", "version": GENERATOR_VERSION, "object": object_short,
            "hand": get_hand("adroit").version, "env": play.PLAY_VERSION, "scene": SCENE_VERSION,
            "asset": asset.cache_key, "grasp": asdict(params)}


@functools.lru_cache(maxsize=64)
def _cached(object_short: str, params: GraspParams, mesh: str) -> Reference:
    from dexbench.assets.cache import build_once
    from dexbench.assets.objects import load_object

    key = {**reference_key(object_short, params, load_object(object_short, mesh=mesh)),
           "mujoco": mujoco.__version__}

    def build(folder: Path) -> dict:
        demonstrate(object_short, params, mesh=mesh).save(folder / "reference.npz")
        return {"object": object_short}

    entry, _ = build_once("references", key, build)
    return Reference.load(entry / "reference.npz")


def shipped_name(object_short: str, variant: str) -> str:
    """The shipped file of a built-in reference (`dexbench.assets.shipped`)."""
    return f"references/{variant}-{object_short}.npz"


#: Built-in carry variants: reference name → carry direction added to the grasp's (rad). The
#: canonical ``builtin`` carries along +x; the others reuse the same grasp and carry away from the
#: robot (+y) or along −x (*choice*: more Relocate/Track tasks on a fresh machine).
CARRY_VARIANTS = {"builtin": 0.0, "builtin_far": math.pi / 2, "builtin_opposite": math.pi}


def builtin_reference(object_short: str, variant: str = "builtin",
                      mesh: str = "procedural") -> Reference:
    """The built-in reference of an object (``variant`` from `CARRY_VARIANTS`) on the ``mesh``
    kind: the shipped one for procedural meshes, else generated here once and cached."""
    from dexbench.assets import shipped
    from dexbench.assets.objects import load_object

    asset = load_object(object_short, mesh=mesh)
    grasp = grasp_for(object_short, asset.source)
    if CARRY_VARIANTS[variant]:
        grasp = replace(grasp, goal_angle=grasp.goal_angle + CARRY_VARIANTS[variant])
    path = shipped.lookup(shipped_name(object_short, variant),
                          reference_key(object_short, grasp, asset))
    if path is not None:
        return _load_shipped(str(path)).copy()
    return _cached(object_short, grasp, asset.source).copy()


@functools.lru_cache(maxsize=128)
def _load_shipped(path: str) -> Reference:
    return Reference.load(path)


# ---------------------------------------------------------------------------- grasp search
def evaluate_grasp(object_short: str, p: GraspParams, mesh: str = "procedural") -> dict[str, float]:
    """Score a grasp: how far the object ended from the intended goal, and how high it rose."""
    ref = demonstrate(object_short, p, physical_only=True, mesh=mesh)
    start = ref.object_pos[0, 0]
    final = ref.object_pos[-1, 0]
    intended = start + goal_offset(p.goal_angle)
    return {"goal_error": float(np.linalg.norm(final - intended)),
            "lift": float(ref.object_pos[:, 0, 2].max() - start[2]),
            "final_lift": float(final[2] - start[2])}


def search_grasp(object_short: str, samples: int = 48, seed: int = 0,
                 mesh: str = "procedural") -> tuple[GraspParams, dict]:
    """Random search + local refinement over `GraspParams` (deterministic for a seed)."""
    rng = np.random.default_rng(seed)
    lo = np.array([-0.05, -0.16, -0.08, 0.4, 0.2, 0.3, -0.5, -1.3, 0.0])
    hi = np.array([0.05, -0.03, 0.04, 1.2, 1.05, 1.3, 0.5, 0.0, math.pi / 2])
    fields = ("dx", "dy", "dz", "close", "thumb_rot", "thumb_flex", "thumb_mid", "thumb_tip", "yaw")

    def make(x: np.ndarray) -> GraspParams:
        return GraspParams(**{f: float(v) for f, v in zip(fields, x, strict=True)})

    def score(res: dict) -> float:
        return res["goal_error"]

    best_x = np.array([getattr(DEFAULT_GRASP, f) for f in fields])
    best = evaluate_grasp(object_short, make(best_x), mesh)
    for i in range(samples):
        if i < samples // 2:
            x = lo + rng.random(len(lo)) * (hi - lo)
        else:
            x = np.clip(best_x + rng.normal(0, 0.15, len(lo)) * (hi - lo), lo, hi)
        try:
            res = evaluate_grasp(object_short, make(x), mesh)
        except RuntimeError:
            continue
        if score(res) < score(best):
            best, best_x = res, x
    return make(best_x), best


def main(argv: list[str] | None = None) -> None:
    import argparse

    from dexbench.assets.objects import OBJECTS

    parser = argparse.ArgumentParser(description="search the built-in grasps")
    parser.add_argument("--search", nargs="*", default=None, help="objects (default: all)")
    parser.add_argument("--samples", type=int, default=48)
    args = parser.parse_args(argv)
    from dexbench.assets.objects import load_object

    names = args.search or [o.short for o in OBJECTS]
    table = json.loads(GRASPS_FILE.read_text()) if GRASPS_FILE.is_file() else {}
    for name in names:
        source = load_object(name).source
        params, res = search_grasp(name, args.samples, mesh=source)
        table[name if source == "procedural" else f"{name}:{source}"] = {
            "params": asdict(params), "result": res}
        print(name, {k: round(v, 3) for k, v in res.items()}, flush=True)
        GRASPS_FILE.write_text(json.dumps(table, indent=1, sort_keys=True) + "\n")


if __name__ == "__main__":
    main()
