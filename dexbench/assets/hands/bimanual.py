"""Two hands in one scene: the right and left hands of one model, as one composite `HandSpec`.

The right hand's model is the base; the left hand's (mount included) is attached with the prefix
``L_``, so its joints, bodies and actuators are ``L_<name>``. Both mounts keep their own home (the
wrist at the Adroit palm position; the Adroit pair's two forearms share the base point
(0, −0.7, 0.2), its arm joints moving each whole arm); at reset each hand stands at its
retargeted start pose. The Adroit pair (``adroit`` + its mirror image ``adroit_left``) needs only
pip packages; the Shadow and Allegro pairs need the Menagerie models.
Joints, servos and keypoints are the right hand's then the left hand's: keypoints are
(right wrist, right tips, left wrist, left tips), M = 2 × 6 for five-finger hands.
"""

from __future__ import annotations

import functools
from dataclasses import replace

import mujoco

from dexbench.assets.hands.spec import HandSpec, Keypoint

PREFIX = "L_"
#: Models with both a right and a left hand: pair name → (right hand, left hand).
PAIRS = {"adroit": ("adroit", "adroit_left"), "shadow": ("shadow", "shadow_left"),
         "allegro": ("allegro", "allegro_left")}


def _model(right: HandSpec, left: HandSpec) -> mujoco.MjSpec:
    spec = right.model()
    spec.attach(left.model(), prefix=PREFIX, frame=spec.worldbody.add_frame())
    return spec


@functools.lru_cache(maxsize=8)
def bimanual(name: str) -> HandSpec:
    """The two-hand robot of model ``name`` (a key of `PAIRS`)."""
    from dexbench.assets.hands import get_hand

    right, left = (get_hand(h) for h in PAIRS[name])
    p = PREFIX
    return HandSpec(
        name=f"{name}_bimanual",
        side="both",
        model=lambda: _model(right, left),
        source=f"{right.source} + {left.source} (left prefixed {p})",
        joints=right.joints + tuple(p + j for j in left.joints),
        kp={**right.kp, **{p + j: v for j, v in left.kp.items()}},
        servo_joints=right.servos + tuple(p + j for j in left.servos),
        kv={**right.kv, **{p + j: v for j, v in left.kv.items()}},
        joint_ranges={**right.joint_ranges, **{p + j: r for j, r in left.joint_ranges.items()}},
        force_limits={**right.force_limits, **{p + j: f for j, f in left.force_limits.items()}},
        keypoints=right.keypoints + tuple(replace(k, body=p + k.body) for k in left.keypoints),
        link_groups={**right.link_groups, **{p + b: g for b, g in left.link_groups.items()}},
        home_qpos=right.home_qpos + left.home_qpos,
        root_body=right.root_body,
        extra_roots=(p + left.root_body,),
        version=right.version * 100 + left.version,
        parts=(right, left),
    )


__all__ = ["bimanual", "PAIRS", "Keypoint"]
