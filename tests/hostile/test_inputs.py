"""Hostile inputs outside the leaderboard (issue 14): non-bool boolean env options, empty or
overflowing reward specs, references in the wrong units, policy specs with invisible characters.
Each case asserts a one-line error naming the input and the fix, raised before any env is built
or episode run."""

from __future__ import annotations

import re

import gymnasium as gym
import numpy as np
import pytest

from dexbench.cli import main
from dexbench.errors import DexBenchError, EnvOptionError, ReferenceFormatError
from dexbench.evaluation import evaluate
from dexbench.policies import PolicySpecError, load_policy
from dexbench.references import Reference
from dexbench.rewards import parse_reward_spec
from dexbench.tasks.factory import make_env
from dexbench.tasks.options import check_env_options

TASK = "DexBench/Relocate-mustard-v2"


def _one_line(exc: pytest.ExceptionInfo) -> str:
    text = str(exc.value)
    assert "\n" not in text
    return text


# ---------------------------------------------------------------- boolean env options
@pytest.mark.parametrize("name, value", [
    ("teleport_object", "no"), ("teleport_object", 1), ("teleport_object", None),
    ("reference_cut", "False"), ("augment", "yes"), ("augment", 0.0),
])
def test_non_bool_boolean_options_are_refused(name, value):
    with pytest.raises(EnvOptionError) as err:
        check_env_options({name: value})
    assert _one_line(err) == (f"{name}={value!r} is not a bool ({type(value).__name__}): pass "
                              f"{name}=True or {name}=False")
    assert isinstance(err.value, TypeError)


@pytest.mark.parametrize("build", [
    lambda: gym.make(TASK, teleport_object="no"),
    lambda: make_env(TASK, teleport_object="no"),
    lambda: evaluate([TASK], "zero", 1, 0, env_kwargs={"teleport_object": "no"}),
])
def test_teleport_no_is_refused_before_an_env_is_built(build):
    """The probe: ``teleport_object="no"`` turned teleport on."""
    with pytest.raises(EnvOptionError) as err:
        build()
    assert _one_line(err).startswith("teleport_object='no' is not a bool (str): pass "
                                     "teleport_object=True or teleport_object=False")


def test_real_bools_pass_and_are_normalised():
    out = check_env_options({"teleport_object": np.True_, "reference_cut": False, "augment": None,
                             "reward": None, "camera": "front"})
    assert out == {"teleport_object": True, "reference_cut": False, "augment": None,
                   "reward": None, "camera": "front"}
    assert type(out["teleport_object"]) is bool


# ---------------------------------------------------------------- reward specs
@pytest.mark.parametrize("spec, reason", [
    ("", "reward spec '' is empty: give e.g. 'position' or leave reward out (None) for the task's "
         "default"),
    ("  ", "reward spec '  ' is empty: give e.g. 'position' or leave reward out (None) for the "
           "task's default"),
    ("1e309*position", "reward spec '1e309*position': weight 1e309 of position is not a finite "
                       "number <= 1e+06: use a smaller weight"),
    ("position+2e6*position", "reward spec 'position+2e6*position': weight 2e6 of position is not a "
                              "finite number <= 1e+06: use a smaller weight"),
    (5, "reward spec 5 is not a string (int): give e.g. 'position+0.5*contact_force' (or None for "
        "the task's default)"),
])
def test_bad_reward_specs_are_refused(spec, reason):
    with pytest.raises(DexBenchError) as err:
        parse_reward_spec(spec)
    assert _one_line(err) == reason


@pytest.mark.parametrize("build", [
    lambda: gym.make(TASK, reward=""),
    lambda: make_env(TASK, reward="1e309*position"),
    lambda: evaluate([TASK], "zero", 1, 0, env_kwargs={"reward": ""}),
])
def test_an_empty_or_infinite_reward_is_refused_before_an_env_is_built(build):
    """The probe: ``reward=""`` silently meant the default, ``1e309*position`` gave inf."""
    with pytest.raises(DexBenchError, match=r"^reward spec '(|1e309\*position)'(:| is empty)"):
        build()


def test_cli_refuses_an_empty_reward_in_one_line(capsys):
    assert main(["evaluate", "--task", TASK, "--policy", "zero", "--reward", ""]) == 2
    err = capsys.readouterr().err.strip()
    assert err == ("dexbench: error: reward spec '' is empty: give e.g. 'position' or leave reward "
                   "out (None) for the task's default")


def test_finite_weights_still_parse():
    assert parse_reward_spec("position+0.5*position+1e6*position") == [
        (1.0, "position"), (0.5, "position"), (1e6, "position")]


# ---------------------------------------------------------------- references
def _reference(**changes) -> Reference:
    T = 5
    arrays = {"object_pos": np.tile([0.1, -0.2, 0.05], (T, 1, 1)),
              "human_keypoints": np.full((T, 1, 21, 3), 0.1),
              "robot_keypoints": {"adroit": np.full((T, 6, 3), 0.2)},
              "contacts": {"frame": np.array([1]), "object": np.array([0]),
                           "point": np.array([[0.1, 0.0, 0.0]]),
                           "normal": np.array([[0.0, 0.0, 1.0]])}}
    arrays.update(changes)
    return Reference(object_ids=("ycb/006_mustard_bottle",), object_quat=np.tile(
        [1.0, 0, 0, 0], (T, 1, 1)), hand_sides=("right",), pregrasp_step=1, **arrays)


def _scaled(key: str, factor: float) -> Reference:
    ref = _reference()
    if key == "robot_keypoints":
        ref.robot_keypoints["adroit"] *= factor
    elif key == "contacts_point":
        ref.contacts["point"] *= factor
    else:
        setattr(ref, key, getattr(ref, key) * factor)
    return ref


@pytest.mark.parametrize("key, field, value", [
    ("object_pos", "object_pos", "1e+29"),
    ("human_keypoints", "human_keypoints", "1e+29"),
    ("robot_keypoints", "robot_keypoints/adroit", "2e+29"),
    ("contacts_point", "contacts_point", "1e+29"),
])
def test_references_beyond_the_bound_are_refused(key, field, value):
    """The probe: positions x 1e30 were accepted and scored E_o 1.4e31 cm."""
    with pytest.raises(ReferenceFormatError) as err:
        _scaled(key, 1e30).validate("hostile.npz")
    assert re.fullmatch(rf"hostile\.npz: {re.escape(field)} has a coordinate -?{re.escape(value)} m "
                        r"beyond \+-10 m \(first at index \[0, 0(, 0)*\]\); store metres in the "
                        r"world frame \(table top z = 0\)", _one_line(err))


def test_a_reference_file_in_the_wrong_units_is_refused_on_load(tmp_path):
    ref = _scaled("object_pos", 1e30)
    path = tmp_path / "hostile.npz"
    np.savez(path, **ref.to_arrays())  # (Reference.save would refuse to write it)
    with pytest.raises(ReferenceFormatError, match=r"object_pos has a coordinate 1e\+29 m beyond"):
        Reference.load(path)


def test_a_non_finite_reference_is_refused_and_unknown_keypoints_pass():
    with pytest.raises(ReferenceFormatError, match=r"object_pos has NaN/inf"):
        _scaled("object_pos", np.inf).validate()
    kp = np.full((5, 1, 21, 3), 0.1)
    kp[2, 0, 3] = np.nan  # an unknown keypoint: NaN is allowed
    assert _reference(human_keypoints=kp).validate() is not None
    assert _scaled("object_pos", 50.0).validate() is not None  # 5 m: within the bound


# ---------------------------------------------------------------- policy specs
@pytest.mark.parametrize("spec, char", [
    ("oracle\u200b", "U+200B at 6"), ("zer\u00a0o", "U+00A0 at 3"), ("re\x00play", "U+0000 at 2"),
    ("\u202ezero", "U+202E at 0"),
])
def test_policy_specs_with_invisible_characters_are_refused(spec, char):
    with pytest.raises(PolicySpecError) as err:
        load_policy(spec)
    assert _one_line(err) == (f"policy spec {spec!r} has an invisible or non-printable character "
                              f"({char}): retype it without it")


def test_an_invisible_spec_is_refused_before_any_episode():
    with pytest.raises(PolicySpecError, match=r"U\+200B"):
        evaluate([TASK], "oracle\u200b", 1, 0)


def test_surrounding_white_space_and_non_strings():
    assert type(load_policy(" zero\n")).__name__ == "ZeroPolicy"
    with pytest.raises(PolicySpecError, match=r"^policy spec None is a NoneType: give a string"):
        load_policy(None)
