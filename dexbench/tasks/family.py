"""A task family: goal, horizon, success metrics and default reward, as data + small functions.

The environment core (`dexbench.tasks.env.DexEnv`) is shared; a family only says what is asked.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field, is_dataclass
from typing import Any

import numpy as np

from dexbench.metrics.horizon import POSITION_CAP
from dexbench.metrics.layout import KeypointLayout
from dexbench.references.reference import Reference
from dexbench.timing import CONTROL_DT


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
    dt: float = CONTROL_DT  # s per frame
    n_hands: int = 1  # keypoints stack this many hands (wrist first in each)
    object_meshes: tuple = ()  # per object, its visual mesh file (str), for shape-aware metrics
    n_frames: int | None = None  # frames of the whole horizon (horizon + 1); None: N
    horizon_pregrasp: np.ndarray | None = None  # (n_frames,) pre-grasp mask of the whole horizon
    physics_error: bool = False  # ended by a physics error (then also ``failed``)
    object_symmetric: tuple = ()  # per object, bool: scored with ADD-S (catalogue ``symmetric``)
    hand_reference_frozen: bool = False  # the reference holds the hand at its pregrasp (TCDM/GRAB)
    goal_quat: np.ndarray | None = None  # (K, 4) final reference orientations (wxyz)
    hand_penetration: np.ndarray | None = None  # (N,) deepest hand–object penetration (m, ≥ 0)
    keypoint_layout: KeypointLayout | None = None  # which keypoint is which; None: stacked hands
    extra: Mapping[str, np.ndarray] = field(default_factory=dict)  # (N,) per frame, by name
    params: Mapping[str, Any] = field(default_factory=dict)  # the episode's drawn parameters

    @property
    def n_valid(self) -> int:
        """Valid frames recorded (N)."""
        return len(self.object_pos)

    @property
    def layout(self) -> KeypointLayout:
        """``keypoint_layout``, or ``n_hands`` equal hands, each wrist first."""
        if self.keypoint_layout is not None:
            return self.keypoint_layout
        return KeypointLayout.stacked(self.keypoints.shape[1], self.n_hands)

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


def hand_reference_frozen(reference: Reference) -> bool:
    """The reference holds the hand at its pregrasp for the whole clip (TCDM/GRAB): tracking
    gates on the object only, as TCDM scores it."""
    meta = reference.meta
    return meta.get("hand_reference") == "pregrasp_only" or meta.get("source") in ("tcdm", "tcdm_grab")


FAILURE_DISTANCE = POSITION_CAP  # m, SPEC §4: the off-track distance is the error cap


def off_track(state: Any, distance: float, n_objects: int = 1) -> np.ndarray | bool:
    """SPEC §4's failure rule: after the pre-grasp phase, one of the first ``n_objects`` objects
    is more than ``distance`` (m) from its reference. Works on one `StepState` or a batch (leading
    axes on every field); returns a bool, or a (B,) bool array."""
    if np.ndim(state.pregrasp) == 0:  # one state: plain arithmetic beats array calls (~1 µs)
        if state.pregrasp:
            return False
        for dx in state.objects_pos[:n_objects] - state.ref_objects_pos[:n_objects]:
            if float(dx @ dx) > distance * distance:
                return True
        return False
    pos = np.asarray(state.objects_pos)[..., :n_objects, :]
    ref = np.asarray(state.ref_objects_pos)[..., :n_objects, :]
    far = (((pos - ref) ** 2).sum(axis=-1) > distance * distance).any(axis=-1)
    out = far & ~np.asarray(state.pregrasp, dtype=bool)
    return bool(out) if out.ndim == 0 else out


class FamilyHooks:
    """What a family does at run time beyond data, per environment (dm_control's ``Task``):
    made once per `DexEnv`, after its model compiles, from the env's public views (``model``,
    ``data``, ``index``, ``hand``, ``task``, ``control_dt``, ``horizon``). The defaults are the
    shared behaviour; a family overrides what it needs (Conveyor: `ConveyorHooks`).

    Order within an episode: `init_episode` at ``reset`` (before the start state is drawn), then
    `episode_reference` once the start has settled; every step (and at reset) `extra_state`
    after the physics, then `failure` and `step_info` on the step's `StepState`; `final_metrics`
    when the episode ends.
    """

    #: What the family draws as its whole start distribution itself (`init_episode`), e.g.
    #: "the belt speed"; "" = none. When set, the env's seeded start modes
    #: (`dexbench.tasks.starts`) do not apply and its start state is not cached.
    own_start: str = ""

    def __init__(self, env: Any) -> None:
        self.env = env
        self.failure_distance = FAILURE_DISTANCE
        self._tracked = min(env.family.tracked_objects, len(env.task.objects))

    def init_episode(self, rng: np.random.Generator, options: Mapping[str, Any] | None) -> dict:
        """Draw this episode's own parameters with the env's seeded generator (recorded in
        ``EpisodeRecord.params``); the default has none."""
        return {}

    def episode_reference(self, ep: Any) -> Any:
        """The episode reference (`dexbench.tasks.starts.EpisodeReference`) once the start state
        has settled (``env.data`` holds it); the default keeps ``ep``."""
        return ep

    def extra_state(self) -> dict[str, Any]:
        """The family's own per-step quantities from ``env.data`` (`StepState.extra`; scalar
        values are recorded per frame in ``EpisodeRecord.extra``)."""
        return {}

    def success(self, state: Any) -> bool:
        """``info["is_success"]`` before the last step: the family's headline success of the
        episode so far (`Family.success_so_far` on the record so far). Called once per recorded
        frame, in order (``state.step`` 0 first); a family may keep running sums instead."""
        return self.env.family.success_so_far(self.env.episode_record(full_horizon=False))

    def failure(self, state: Any) -> str | None:
        """Why the episode fails at this step, or None: the off-track rule (`off_track`, SPEC §4)
        on the family's tracked objects (reason ``off_track``)."""
        return "off_track" if off_track(state, self.failure_distance, self._tracked) else None

    def step_info(self, state: Any) -> dict[str, Any]:
        """Per-step diagnostics merged into ``info``."""
        return {}

    def final_metrics(self) -> dict[str, float]:
        """Numbers that need the live simulation at the episode's end (added to
        ``episode_metrics``)."""
        return {}


@dataclass(frozen=True)
class Family:
    """What a family asks. ``metrics(record)`` returns ``episode_metrics``; ``success_key`` names
    the metric that counts as success; ``min_manipulation_steps`` pads short references.

    ``config``: a frozen dataclass of the constants that define the family's tasks beyond the
    scene and reference (thresholds, windows, the belt's speeds); `config_dict` goes into every
    task's fingerprint (`dexbench.tasks.fingerprint`), so changing one changes the task.

    Hooks, for families that need more than the shared environment:
    ``scene(spec)`` adds elements (a belt, a second table) to the `mujoco.MjSpec` before it
    compiles; ``hooks`` is the `FamilyHooks` class made per env (episode parameters, the
    episode reference after settling, extra per-step state, the failure rule, ``info`` entries,
    metrics from the live simulation); ``passive_actuators`` names actuators the scene adds that
    are not the policy's (left out of the action space);
    ``make_reference(base, objects, hand)`` turns the library reference (``base``, with its
    `ObjectAsset`s ``objects``) into the family's own (e.g. append a synthetic tilt segment, or
    build a belt motion) before it is retargeted to ``hand``; it may return new objects too, as
    ``(reference, objects)``; ``tracked_objects``: how many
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
    hooks: type[FamilyHooks] = FamilyHooks
    passive_actuators: tuple[str, ...] = ()
    make_reference: Callable[..., Any] | None = None
    tracked_objects: int = 1
    two_hands: bool = False  # the id's hand names a model; the task uses its right + left hands
    cut_reference: Callable[[Reference], Reference] | None = None
    step_success: Callable[[EpisodeRecord], bool] | None = None
    records_penetration: bool = False
    config: Any = None

    def config_dict(self) -> dict[str, Any]:
        """``config`` as plain data (its class name under ``"kind"``); {} without one."""
        if self.config is None:
            return {}
        if not is_dataclass(self.config):
            raise TypeError(f"family {self.name}: config must be a dataclass instance")
        return {"kind": type(self.config).__name__, **asdict(self.config)}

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
        """(K, 3) goal positions (m, world): the final reference object positions, or, for a
        certified reference, the goal of the task it certifies (``meta["human_goal"]``: the
        oracle's motion is the reference, the human demonstration's goal stays the target)."""
        if "human_goal" in ref.meta:
            return np.asarray(ref.meta["human_goal"], dtype=float).reshape(ref.object_pos.shape[1:])
        return ref.object_pos[-1].copy()
