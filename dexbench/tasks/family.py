"""A task family: goal, horizon, success metrics and default reward, as data + small functions.

The environment core (`dexbench.tasks.env.DexEnv`) is shared; a family only says what is asked.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from dexbench.references.reference import Reference


@dataclass(frozen=True)
class EpisodeRecord:
    """What an episode leaves for its metrics. N = valid frames recorded (reset frame included).

    Positions are world-frame metres; ``finger_contact`` rows are (palm, thumb, index, middle,
    ring, little) contact with the first object.

    Full horizon (SPEC §6, `dexbench.metrics.horizon`): ``n_frames`` is the number of frames of the
    whole episode (horizon + 1). When the episode ended before it (N < ``n_frames``) the metrics
    score the missing frames as failures (`dexbench.metrics.horizon.pad_to_horizon`);
    ``n_frames`` None scores the N recorded frames only (the episode so far, or a hand-built
    record). After a physics error the record ends at the last frame before the blow-up.
    """

    object_pos: np.ndarray  # (N, K, 3)
    object_quat: np.ndarray  # (N, K, 4)
    ref_object_pos: np.ndarray  # (N, K, 3)
    ref_object_quat: np.ndarray  # (N, K, 4)
    keypoints: np.ndarray  # (N, M, 3) palm + fingertips
    ref_keypoints: np.ndarray  # (N, M, 3)
    finger_contact: np.ndarray  # (N, 6) bool
    pregrasp: np.ndarray  # (N,) bool
    goal: np.ndarray  # (K, 3)
    start_object_pos: np.ndarray  # (K, 3)
    failed: bool = False  # ended early by a failure (object off track, physics error)
    object_points: tuple = ()  # per object, (P, 3) fixed surface samples in its frame (m)
    dt: float = 0.025  # s per frame
    n_hands: int = 1  # keypoints stack this many hands (wrist first in each)
    object_meshes: tuple = ()  # per object, its visual mesh file (str), for shape-aware metrics
    n_frames: int | None = None  # frames of the whole horizon (horizon + 1); None: N
    horizon_pregrasp: np.ndarray | None = None  # (n_frames,) pre-grasp mask of the whole horizon
    physics_error: bool = False  # ended by a physics error (then also ``failed``)
    object_symmetric: tuple = ()  # per object, bool: scored with ADD-S (catalogue ``symmetric``)
    hand_reference_frozen: bool = False  # the reference holds the hand at its pregrasp (TCDM/GRAB)
    goal_quat: np.ndarray | None = None  # (K, 4) final reference orientations (wxyz)
    hand_penetration: np.ndarray | None = None  # (N,) deepest hand–object penetration (m, ≥ 0)

    @property
    def n_valid(self) -> int:
        """Valid frames recorded (N)."""
        return len(self.object_pos)

    @property
    def horizon_frames(self) -> int:
        """Frames the metrics score: ``n_frames``, or N without one."""
        return self.n_valid if self.n_frames is None else max(int(self.n_frames), self.n_valid)

    def manipulation(self) -> np.ndarray:
        """(``horizon_frames``,) bool: frames after the pre-grasp phase, over the whole horizon."""
        from dexbench.metrics.horizon import pad_mask

        return ~pad_mask(self.pregrasp, self.horizon_frames, self.horizon_pregrasp)

    def final_goal_quat(self) -> np.ndarray:
        """(K, 4) final reference orientations: ``goal_quat``, else the last recorded reference."""
        return self.ref_object_quat[-1] if self.goal_quat is None else np.asarray(self.goal_quat)


@dataclass(frozen=True)
class Family:
    """What a family asks. ``metrics(record)`` returns ``episode_metrics``; ``success_key`` names
    the metric that counts as success; ``min_manipulation_steps`` pads short references.

    Optional hooks, for families that need more than the shared environment:
    ``scene(spec)`` adds elements (a belt, a second table) to the `mujoco.MjSpec` before it
    compiles; ``step_info(env)`` returns per-step diagnostics merged into ``info``;
    ``env_class`` is a `DexEnv` subclass to use instead of `DexEnv`;
    ``make_reference(base, objects, hand)`` turns the catalogue reference (``base``, with its
    `ObjectAsset`s ``objects``) into the family's own (e.g. append a synthetic tilt segment, or
    build a belt motion) before it is retargeted to ``hand``; it may return new objects too, as
    ``(reference, objects)``; ``final_metrics(env)`` adds numbers that need the live simulation
    (e.g. the contact wrench at the end) to ``episode_metrics``; ``tracked_objects``: how many
    leading objects end the episode when they leave their reference (SPEC §4: 0.25 m) — they are
    also the objects a seeded start perturbs (`dexbench.tasks.starts`).
    ``cut_reference(ref)`` shortens the *retargeted* reference (Relocate: ViViDex's cut where the
    object has risen 0.1 m); it runs after `dexbench.references.retarget.for_hand`, so the shipped
    joint trajectories, keyed by the uncut reference's keypoints, stay valid.

    Success every step (``info["is_success"]``, SPEC §6): ``step_success(record so far)`` — the
    family's headline success evaluated on the frames so far (`success_so_far`); None uses
    ``metrics(record)[success_key]``. On the episode's last step ``info["is_success"]`` is
    ``episode_metrics[success_key]``, which this rule reproduces on the final record.
    ``records_penetration``: the env records the hand–object penetration depth every frame
    (``EpisodeRecord.hand_penetration``; costs a pass over the contacts per step).
    """

    name: str
    goal_text: str
    success_text: str
    default_reward: str
    metrics: Callable[[EpisodeRecord], dict[str, float]]
    success_key: str
    min_manipulation_steps: int = 0
    scene: Callable[[Any], None] | None = None
    step_info: Callable[[Any], dict] | None = None
    env_class: type | None = None
    make_reference: Callable[..., Any] | None = None
    final_metrics: Callable[[Any], dict[str, float]] | None = None
    tracked_objects: int = 1
    two_hands: bool = False  # the id's hand names a model; the task uses its right + left hands
    cut_reference: Callable[[Reference], Reference] | None = None
    step_success: Callable[[EpisodeRecord], bool] | None = None
    records_penetration: bool = False

    def success_so_far(self, rec: EpisodeRecord) -> bool:
        """The headline success of the episode recorded so far (see the class docstring)."""
        if self.step_success is not None:
            return bool(self.step_success(rec))
        return bool(self.metrics(rec)[self.success_key] == 1.0)

    def horizon(self, ref: Reference) -> int:
        """Control steps per episode: the reference length, padded (by holding the last frame) so
        that at least ``min_manipulation_steps`` follow the pre-grasp phase."""
        return max(ref.T - 1, ref.pregrasp_step + self.min_manipulation_steps)

    def goal(self, ref: Reference) -> np.ndarray:
        """(K, 3) goal positions (m): the final reference object positions."""
        return ref.object_pos[-1].copy()
