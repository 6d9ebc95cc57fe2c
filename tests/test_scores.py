"""Scores that mean what they say, checked on the environments: ``info["is_success"]`` per family,
the record after a physics error, the Grasp quality of an untouched object, frozen-hand Track
gates, ADD-S on a symmetric task, degenerate policies never beating replay, and each family's own
summary columns."""

from __future__ import annotations

import io
import math

import numpy as np
import pytest
from family_examples import EXAMPLES, available, missing_data

from dexbench.evaluation.summary import (
    FAMILY_COLUMNS,
    SUCCESS_KEYS,
    episode_text,
    markdown_table,
    summarise,
    table_sections,
)
from dexbench.tasks.factory import FAMILY_MODULES, get_family, make_env

#: The scripted success per family: replay, or the reference oracle (objects teleported along the
#: reference) where replay does not succeed on the built-in task. Conveyor: none (record-built).
SUCCEEDS = {"Relocate": "replay", "Track": "replay", "Grasp": "replay", "Pour": "reference",
            "PlaceInside": "replay", "Bimanual": "reference", "Articulate": "reference"}


def _play(task_id: str, policy: str, fling_at: int | None = None):
    """Run one episode; ``policy``: replay, reference (replay + teleport), zero, hold (always
    ``reference_actions[0]``) or fling (replay, then all actions +1 from step ``fling_at``)."""
    # The nominal start: the scripted successes replay (or teleport along) the demonstration as is.
    env = make_env(task_id, teleport_object=policy == "reference", start="nominal")
    _, info = env.reset(seed=0)
    flags = [info["is_success"]]
    actions = env.reference_actions
    k = 0
    while True:
        nxt = actions[min(k + 1, len(actions) - 1)]
        a = {"replay": nxt, "reference": nxt, "zero": np.zeros_like(nxt), "hold": actions[0],
             "fling": nxt if fling_at is None or k < fling_at else np.ones_like(nxt)}[policy]
        _, _, term, trunc, info = env.step(a)
        k += 1
        flags.append(info["is_success"])
        if term or trunc:
            return env, info, flags


@pytest.fixture(scope="module")
def episodes():
    out = {}
    for fam, tid in available().items():
        out[fam, "zero"] = _play(tid, "zero")
        if fam in SUCCEEDS:
            out[fam, "success"] = _play(tid, SUCCEEDS[fam])
    return out


# ------------------------------------------------------------------------------ info["is_success"]


@pytest.mark.parametrize("family", sorted(EXAMPLES))
def test_is_success_every_step_and_the_episode_success_at_the_end(episodes, family):
    if missing_data(family):
        pytest.skip(missing_data(family))
    for kind in ("success", "zero"):
        if (family, kind) not in episodes:
            continue
        env, info, flags = episodes[family, kind]
        key = env.family.success_key
        assert all(isinstance(f, bool) for f in flags)  # reset and every step
        assert info["is_success"] == (info["episode_metrics"][key] == 1.0)
        assert info["is_success"] == (kind == "success"), (family, kind, info["episode_metrics"])
        # The per-step rule on the final frames reproduces the episode's success.
        assert env.family.success_so_far(env.episode_record(full_horizon=False)) == info["is_success"]
        if kind == "zero":
            assert not any(flags[-5:])


def test_is_success_follows_the_episode_so_far(episodes):
    # Relocate: the object reaches the goal with a grasp only late in the replay.
    _, _, flags = episodes["Relocate", "success"]
    assert not flags[0] and not flags[10] and flags[-1]
    # Grasp: held for 2 s only in the last frames (the hold starts once the object is lifted).
    _, _, flags = episodes["Grasp", "success"]
    first = flags.index(True)
    assert first > 80 and all(flags[first:])
    # Track: the gate so far holds from the start for replay.
    _, _, flags = episodes["Track", "success"]
    assert all(flags)


def test_conveyor_success_from_a_scripted_record():
    """Held at the end (object centred between thumb and fingers, lifted 2 cm, thumb + index
    touching), no arm contact before the grasp: success; an arm touch before the grasp fails it."""
    from dataclasses import replace

    from dexbench.tasks.conveyor import CONVEYOR
    from dexbench.tasks.family import EpisodeRecord

    n = 4
    obj = np.array([[0.0, 0.0, 0.1]] * n)
    obj[1:, 2] += 0.02
    kp = np.zeros((n, 6, 3))
    kp[:, 1] = obj + [0.03, 0, 0]  # thumb on one side
    kp[:, 2:] = (obj - [0.03, 0, 0])[:, None]  # fingers on the other: gripper point = the object
    fc = np.zeros((n, 6), bool)
    fc[1:, 1:3] = True
    ident = np.tile([1.0, 0, 0, 0], (n, 1, 1))
    flags = {name: np.zeros(n, bool) for name in
             ("arm_object_contact", "arm_belt_contact", "object_belt_contact")}
    rec = EpisodeRecord(
        object_pos=obj[:, None], object_quat=ident, ref_object_pos=obj[:, None], ref_object_quat=ident,
        keypoints=kp, ref_keypoints=kp, finger_contact=fc, pregrasp=np.ones(n, bool),
        goal=obj[-1:], start_object_pos=obj[:1], extra=flags, params={"belt_speed": 0.06})
    assert CONVEYOR.metrics(rec)["conveyor_success"] == 1.0 and CONVEYOR.success_so_far(rec)
    touched = replace(rec, extra={**flags, "arm_object_contact": np.array([True, False, False, False])})
    assert CONVEYOR.metrics(touched)["conveyor_success"] == 0.0
    assert not CONVEYOR.success_so_far(touched)
    assert not CONVEYOR.success_so_far(replace(rec, failed=True))


# ------------------------------------------------------------------------------ record and scores


def test_a_physics_error_ends_the_record_before_the_blow_up():
    env = make_env(EXAMPLES["Relocate"])
    env.reset(seed=0)
    for k in range(1, 21):
        env.step(env.reference_actions[k])
    before = env.episode_record().object_pos[-1].copy()
    env.data.qvel[:] = 1e30
    _, _, term, _, info = env.step(env.reference_actions[21])
    assert term and info["terminated_reason"] == "physics_error" and info["is_success"] is False
    rec = env.episode_record()
    assert rec.n_valid == 21 and rec.n_frames == env.horizon + 1  # frames 0-20, not the restore
    assert rec.physics_error and rec.failed
    np.testing.assert_array_equal(rec.object_pos[-1], before)
    start = env.reset(seed=0)[1]["object_pos"]
    assert not np.allclose(before[0], start)  # the object had moved: the restore is not recorded
    m = info["episode_metrics"]
    assert m["SR10_contact"] == 0.0 and m["E_o_cm"] >= 25.0 * (env.horizon - 20) / env.horizon


def test_grasp_quality_of_an_untouched_object_and_of_a_held_one(episodes):
    env, info, _ = episodes["Grasp", "zero"]
    m = info["episode_metrics"]
    assert m["lift_cm"] < 0.1 and not info["finger_contact"].any()  # on the table, untouched
    assert env.state.object_table_contact  # the table does support it: the residual ignores that support
    assert m["wrench_residual"] == 1.0 and m["wrench_residual_raw"] == pytest.approx(1.0)
    assert m["Q1"] == 0.0 and m["penetration_final_mm"] == 0.0 and m["penetration_max_mm"] == 0.0
    env, info, _ = episodes["Grasp", "success"]
    m = info["episode_metrics"]
    assert m["grasp_success"] == 1.0
    assert m["wrench_residual"] < 0.05 and m["Q1"] > 0.0  # held in force closure, balanced
    assert 0.0 <= m["penetration_final_mm"] <= m["penetration_max_mm"] < 5.0


def test_frozen_hand_track_references_gate_on_the_object(data_root):
    from dexbench.registry import list_tasks

    tcdm = [e.id for e in list_tasks(family="Track", source="tcdm")]
    if not tcdm:
        pytest.skip("no TCDM/GRAB Track tasks in the shared data")
    env = make_env("DexBench/Track-grab_banana-pass1-v2" if "DexBench/Track-grab_banana-pass1-v2"
                   in tcdm else tcdm[0])
    assert env.reference.meta.get("hand_reference") == "pregrasp_only"
    env.reset(seed=0)
    for _ in range(3):
        env.step(np.zeros(env.action_space.shape, np.float32))
    assert env.episode_record().hand_reference_frozen
    assert env.episode_metrics()["track_gate_fingertips"] == 0.0
    builtin = make_env(EXAMPLES["Track"])
    builtin.reset(seed=0)
    assert not builtin.episode_record().hand_reference_frozen


def test_a_symmetric_object_is_scored_with_add_s():
    env = make_env("DexBench/Track-tomato_soup_can-v2", teleport_object=True, start="nominal")
    env.reset(seed=0)
    done = False
    k = 0
    while not done:
        k += 1
        _, _, term, trunc, info = env.step(env.reference_actions[min(k, env.horizon)])
        done = term or trunc
    assert env.episode_record().object_symmetric == (True,)
    m = info["episode_metrics"]
    assert m["ADD_S"] == 1.0 and m["ADD_AUC"] == 1.0


@pytest.mark.parametrize("task_id, lower, higher", [
    ("DexBench/Track-mustard-v2", ("E_r_deg", "E_t_cm", "E_ft_cm", "ADD_cm"),
     ("ADD_AUC", "track_success")),
    ("DexBench/Relocate-mustard-v2", ("E_o_cm", "E_h_cm"), ("SR_o", "SR_h", "SR10_contact")),
])
def test_holding_zero_and_fling_and_stop_never_beat_replay(task_id, lower, higher):
    """`hold` (always the first reference action), `zero` and `fling` (replay, then every action
    +1 from step 30: the object leaves the track and the episode ends early) against replay."""
    _, rinfo, _ = _play(task_id, "replay")
    replay = rinfo["episode_metrics"]
    for policy in ("hold", "zero", "fling"):
        env, info, _ = _play(task_id, policy, fling_at=30)
        m = info["episode_metrics"]
        if policy == "fling":
            assert info["terminated_reason"] == "off_track" and env.step_count < env.horizon
        for key in lower:
            assert m[key] >= replay[key], (policy, key, m[key], replay[key])
        for key in higher:
            assert m[key] <= replay[key], (policy, key, m[key], replay[key])


# ------------------------------------------------------------------------------ summary columns


def test_every_family_has_its_own_columns(episodes):
    assert set(FAMILY_COLUMNS) == set(FAMILY_MODULES)
    for fam, cols in FAMILY_COLUMNS.items():
        family = get_family(fam)
        assert cols[0] == family.success_key, fam
        assert family.success_key in SUCCESS_KEYS
        if (fam, "zero") not in episodes:  # its example needs the shared data (missing_data)
            continue
        _, info, _ = episodes[fam, "zero"]
        missing = set(cols) - set(info["episode_metrics"])
        assert not missing, (fam, missing)


def _records(episodes):
    out = []
    for fam in ("Relocate", "Track", "Grasp"):
        env, info, _ = episodes[fam, "success"]
        out.append({"task_id": env.task_id, "seed": 0, "steps": env.step_count, "error": None,
                    "terminated_reason": info["terminated_reason"],
                    "metrics": {**info["episode_metrics"],
                                "success": info["episode_metrics"][env.family.success_key]}})
    return out


def test_tables_and_lines_show_each_familys_columns(episodes):
    from dexbench.cli import _progress, _summary_table
    from dexbench.evaluation.progress import ConsoleProgress

    records = _records(episodes)
    summary = summarise(records)
    sections = table_sections(summary)
    assert [s[0] for s in sections] == ["Relocate", "Track", "Grasp", None]
    assert sections[1][1] == list(FAMILY_COLUMNS["Track"])  # no Relocate column on Track rows
    assert sections[-1][1] == ["success"]
    md = markdown_table(summary)
    track_table = md.split("\n\n")[1]
    assert track_table.startswith("| Track | track_success | E_r_deg |") and "SR10" not in track_table
    text = _summary_table(summary)
    assert "wrench_residual" in text and "ADD_AUC" in text and "overall" in text
    # One family only: its columns, the overall row last.
    relocate_only = summarise(records[:1])
    assert [s[0] for s in table_sections(relocate_only)] == ["Relocate"]
    assert markdown_table(relocate_only).splitlines()[-1].startswith("| **overall** | 1.00")
    # Per-episode lines.
    assert episode_text(records[1]["task_id"], records[1]["metrics"]).startswith(
        "track_success=1  E_r_deg=")
    stream = io.StringIO()
    progress = ConsoleProgress(stream=stream, tty=False)
    progress.begin(1)
    progress(records[2])
    line = stream.getvalue()
    assert "success=1  lift_cm=" in line and "SR10" not in line
    import contextlib

    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        _progress(records[1])
    assert "track_success=1" in out.getvalue() and "SR10" not in out.getvalue()


def test_failed_records_zero_their_own_familys_success():
    from dexbench.evaluation.records import failed_record

    rec = failed_record("DexBench/Track-mustard-v2", 0, "build_error", "boom")
    assert rec["metrics"]["track_success"] == 0.0 and rec["metrics"]["success"] == 0.0
    assert "SR10" not in rec["metrics"] and math.isnan(rec["metrics"]["E_t_cm"])
    rec = failed_record("DexBench/Relocate-mustard-v2", 0, "build_error", "boom")
    assert rec["metrics"]["SR10"] == 0.0 and rec["metrics"]["SR10_contact"] == 0.0
