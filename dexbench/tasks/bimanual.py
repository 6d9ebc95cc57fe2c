"""Bimanual (ManipTrans, CHORD): two hands of one model (right + left) in one scene.

Built-in synthetic references, composed from the built-in single-hand demonstrations (their
Adroit palm + fingertip keypoints; the left hand follows the mirror image of a right-hand one):

- ``carry``: two copies of the object, ``CARRY_DX`` either side of the centre; the right hand
  carries one to +x while the left hand carries the other to −x, at the same time;
- ``handover``: the right hand picks the object up at +``HANDOVER_DX``, carries it to the centre
  and puts it down, withdraws, and the left hand (waiting out of the way) picks it up there and
  carries it to −x.

Success: the Track gate and ADD-AUC over all objects and both hands' fingertips (M = 10 for
five-finger hands), over the whole horizon; ``info["is_success"]``: the gate so far. The episode
fails when either hand loses its object (SPEC §4: any object 0.25 m off its reference). Default
reward: ``tracking``. Hands: ``adroit`` (adroit + adroit_left), ``shadow`` and ``allegro`` (the
models with a left hand); the id's hand names the model, e.g. ``Bimanual-mustard-carry-shadow-v2``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dexbench.geometry import mj_quat_to_mat
from dexbench.references.reference import Reference
from dexbench.references.retarget import mirrored, source_keypoints
from dexbench.references.segments import moves
from dexbench.tasks.family import Family
from dexbench.tasks.track import TrackConfig, TrackHooks, track_episode_metrics, track_step_success

REFERENCES = ("carry", "handover")
CARRY_DX = 0.16  # m, objects' start offset from the centre (carry)
HANDOVER_DX = 0.14  # m, where the right hand picks the object up (= its carry length)
LOWER, RELEASE, COME_IN = 20, 16, 20  # frames
RELEASE_RISE = 0.12  # m the right hand rises after putting the object down
WAIT_OFFSET = np.array([-0.15, 0.0, 0.05])  # m, the left hand's waiting pose vs its approach start


@dataclass(frozen=True)
class BimanualConfig:
    """The constants that define a Bimanual task (hashed into its fingerprint)."""

    carry_dx_m: float = CARRY_DX
    handover_dx_m: float = HANDOVER_DX
    frames: tuple[int, int, int] = (LOWER, RELEASE, COME_IN)
    release_rise_m: float = RELEASE_RISE
    wait_offset_m: tuple[float, ...] = tuple(float(v) for v in WAIT_OFFSET)
    gate: TrackConfig = TrackConfig()


def _both(right: np.ndarray, left: np.ndarray) -> np.ndarray:
    return np.stack([right, left], axis=1)  # (T, 2, 21, 3)


def carry_reference(base: Reference) -> Reference:
    """Two objects, carried apart by the two hands at once."""
    rk, _ = source_keypoints(base)
    mir = mirrored(base)
    dx = np.array([CARRY_DX, 0.0, 0.0])
    return Reference(
        object_ids=(base.object_ids[0], base.object_ids[0]),
        object_pos=np.concatenate([base.object_pos + dx, mir.object_pos - dx], axis=1),
        object_quat=np.concatenate([base.object_quat, mir.object_quat], axis=1),
        fps=base.fps, hand_sides=("right", "left"),
        human_keypoints=_both(rk + dx, mir.human_keypoints[:, 0] - dx),
        pregrasp_step=base.pregrasp_step,
        meta={**base.meta, "source": "builtin", "bimanual": "carry"},
    ).validate("bimanual carry")


def handover_reference(right_demo: Reference, base: Reference) -> Reference:
    """Right hand: ``right_demo`` (a carry towards −x) from +HANDOVER_DX, put down at the centre
    in the pose the left hand's demonstration (the mirror of ``base``) starts from."""
    dx = np.array([HANDOVER_DX, 0.0, 0.0])
    r_kp = source_keypoints(right_demo)[0] + dx
    r_pos, r_quat = right_demo.object_pos[:, 0] + dx, right_demo.object_quat[:, 0]
    end, q_end = r_pos[-1], r_quat[-1]
    mir = mirrored(base)
    l_kp, l_pos, l_quat = mir.human_keypoints[:, 0], mir.object_pos[:, 0], mir.object_quat[:, 0]
    # The right hand lowers the object onto the table at the centre, turning it to the pose the
    # (mirrored) left-hand demonstration starts from; the left demo is moved there.
    down = np.array([end[0], end[1], l_pos[0, 2]])
    low_pos, low_quat = moves(end, q_end, [(down, l_quat[0], LOWER)])
    R_end, R_low = mj_quat_to_mat(q_end), mj_quat_to_mat(low_quat)
    hand_low = np.stack([(r_kp[-1] - end) @ R_end @ R.T + p for p, R in zip(low_pos, R_low, strict=True)])
    rise = np.linspace(0, RELEASE_RISE, RELEASE + 1)[1:, None, None] * np.array([0, 0, 1.0])
    hand_up = hand_low[-1] + rise
    shift = down - l_pos[0]
    l_kp, l_pos = l_kp + shift, l_pos + shift

    n_r = len(r_pos) + LOWER + RELEASE
    wait = l_kp[0] + WAIT_OFFSET
    come = wait + np.linspace(0, 1, COME_IN + 1)[1:, None, None] * (l_kp[0] - wait)
    right = np.concatenate([r_kp, hand_low, hand_up,
                            np.repeat(hand_up[-1:], COME_IN + len(l_kp), 0)])
    left = np.concatenate([np.repeat(wait[None], n_r, 0), come, l_kp])
    pos = np.concatenate([r_pos, low_pos, np.repeat(down[None], RELEASE + COME_IN, 0), l_pos])
    quat = np.concatenate([r_quat, low_quat, np.repeat(low_quat[-1:], RELEASE + COME_IN, 0), l_quat])
    return Reference(
        object_ids=(base.object_ids[0],), object_pos=pos[:, None], object_quat=quat[:, None],
        fps=base.fps, hand_sides=("right", "left"), human_keypoints=_both(right, left),
        pregrasp_step=right_demo.pregrasp_step,
        meta={**base.meta, "source": "builtin", "bimanual": "handover"},
    ).validate("bimanual handover")


def bimanual_reference(base, objects, hand, name: str = "carry"):
    """``make_reference`` hook: the ``carry`` or ``handover`` reference of the object."""
    if name == "carry":
        return carry_reference(base), (objects[0], objects[0])
    from dexbench.references.synthetic import builtin_reference

    right_demo = builtin_reference(base.meta["object"], "builtin_opposite", mesh=objects[0].mesh_kind)
    return handover_reference(right_demo, base), objects[:1]


class BimanualHooks(TrackHooks):
    """Track's O(1) ``info["is_success"]`` over every object and both hands."""

    all_objects = True


BIMANUAL = Family(
    name="Bimanual",
    goal_text="two hands: carry two objects apart (carry) or pass one from the right hand to the "
    "left through the table (handover), following the reference",
    success_text="Track gate over all objects and both hands (E_r <= 30 deg, E_t <= 3 cm, "
    "E_ft <= 6 cm over M = 10 fingertips); either hand losing its object fails the episode",
    default_reward="tracking",
    metrics=lambda rec: track_episode_metrics(rec, n_objects=rec.object_pos.shape[1]),
    success_key="track_success",
    step_success=lambda rec: track_step_success(rec, n_objects=rec.object_pos.shape[1]),
    make_reference=bimanual_reference,
    tracked_objects=2,
    two_hands=True,
    hooks=BimanualHooks,
    config=BimanualConfig(),
)
