"""The Minari dataset export (`dexbench.evaluation.minari_export`, ``dexbench data export``):
datasets load back with `minari.load_dataset` and hold exactly what a fresh rollout of the same
seed gives."""

from __future__ import annotations

import textwrap
import time

import numpy as np
import pytest

minari = pytest.importorskip("minari", reason="the Minari export needs the `data` extra (minari[hdf5])")

from dexbench.cli import main  # noqa: E402
from dexbench.evaluation.episode import task_info  # noqa: E402
from dexbench.evaluation.minari_export import (  # noqa: E402
    MinariExportError,
    default_dataset_id,
    export_minari,
    info_keys,
)
from dexbench.evaluation.privilege import has_simulator_access  # noqa: E402
from dexbench.policies import load_policy  # noqa: E402
from dexbench.tasks.factory import make_env  # noqa: E402

TASK = "DexBench/Relocate-mustard-v2"  # built in: no data root needed
TINY_ORACLE = """\
from dexbench.policies.oracle import OraclePolicy


def tiny():
    return OraclePolicy(samples=4, horizon=2, knots=2, mode="mppi")
"""


def fresh_rollout(task_id: str, spec: str, seed: int) -> dict[str, np.ndarray]:
    """One episode by hand, with ``env.step`` (not the evaluator's loop): what the dataset's
    episode of ``seed`` must hold."""
    env = make_env(task_id)
    policy = load_policy(spec)
    obs, info = env.reset(seed=seed)
    out = {"observations": [obs], "actions": [], "rewards": [], "terminations": [],
           "truncations": [], "object_pos": [info["object_pos"]]}
    if callable(getattr(policy, "reset", None)):
        ti = task_info(env, seed)
        if has_simulator_access(policy):
            ti["env"] = env
        policy.reset(ti)
    done = False
    while not done:
        action = np.clip(np.asarray(policy.act(obs), np.float32), -1.0, 1.0)
        obs, reward, terminated, truncated, info = env.step(action)
        for key, value in (("observations", obs), ("actions", action), ("rewards", reward),
                           ("terminations", terminated), ("truncations", truncated),
                           ("object_pos", info["object_pos"])):
            out[key].append(value)
        done = terminated or truncated
    env.close()
    arrays = {k: np.asarray(v) for k, v in out.items()}
    return {**arrays, "terminated_reason": info["terminated_reason"]}


def assert_same_episode(episode, fresh: dict[str, np.ndarray]) -> None:
    assert episode.observations.dtype == np.float32
    np.testing.assert_array_equal(episode.observations, fresh["observations"])
    np.testing.assert_array_equal(episode.actions, fresh["actions"])
    np.testing.assert_array_equal(episode.rewards, fresh["rewards"])
    np.testing.assert_array_equal(episode.terminations, fresh["terminations"])
    np.testing.assert_array_equal(episode.truncations, fresh["truncations"])
    np.testing.assert_array_equal(episode.infos["object_pos"], fresh["object_pos"])
    assert episode.terminations[-1] or episode.truncations[-1]


@pytest.fixture
def minari_root(tmp_path, monkeypatch):
    """An empty Minari datasets folder, set as MINARI_DATASETS_PATH."""
    root = tmp_path / "minari"
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(root))
    return root


def test_default_dataset_ids():
    assert default_dataset_id(TASK, "oracle") == "dexbench/relocate-mustard/oracle-v0"
    assert default_dataset_id("DexBench/Track-mug-shadow-v2", "replay") == \
        "dexbench/track-mug-shadow/replay-v0"
    assert default_dataset_id(TASK, "my_pkg.agents:Deep.MyAgent") == \
        "dexbench/relocate-mustard/myagent-v0"
    assert default_dataset_id(TASK, "tcp://localhost:5555") == "dexbench/relocate-mustard/remote-v0"


def test_info_keys_keep_numbers_and_numeric_arrays_only():
    info = {"object_pos": np.zeros(3), "step": 0, "is_success": False, "phase": "pregrasp",
            "reward_terms": {"pos": 1.0}, "name": np.array(["a"]), "none": None}
    assert info_keys(info) == ["object_pos", "step", "is_success"]


def test_replay_episodes_load_back_equal_to_a_fresh_rollout(minari_root):
    out = export_minari(TASK, "replay", 3, seed=5)
    assert out.dataset_id == "dexbench/relocate-mustard/replay-v0"
    assert out.path == minari_root / out.dataset_id and out.seeds == [5, 6, 7]
    dataset = minari.load_dataset(out.dataset_id)
    assert dataset.total_episodes == 3 and dataset.total_steps == out.steps
    episodes = list(dataset.iterate_episodes())
    fresh = fresh_rollout(TASK, "replay", 5)
    assert_same_episode(episodes[0], fresh)
    # seeds differ per episode: the starts differ
    assert not np.array_equal(episodes[0].observations[0], episodes[1].observations[0])

    meta = dataset.storage.metadata
    fresh_env = make_env(TASK)
    block = meta["dexbench"]
    assert block["fingerprint"] == fresh_env.fingerprint
    assert block["task_id"] == TASK and block["seeds"] == [5, 6, 7]
    assert block["config"]["policy"] == "replay" and block["config"]["privileged"] is False
    assert block["config"]["provenance"]["packages"]["minari"] == minari.__version__
    assert block["info_keys"] == list(info_keys(fresh_env.reset(seed=5)[1]))
    assert set(episodes[0].infos) == set(block["info_keys"])
    assert meta["algorithm_name"] == "replay" and meta["author"] == {"DexBench"}
    assert dataset.env_spec.id == TASK

    ep_meta = list(dataset.storage.get_episode_metadata([0, 1, 2]))
    assert [int(m["seed"]) for m in ep_meta] == [5, 6, 7]
    assert ep_meta[0]["terminated_reason"] == fresh["terminated_reason"]
    assert float(ep_meta[0]["return"]) == pytest.approx(float(episodes[0].rewards.sum()))
    assert "success" in ep_meta[0]["metrics"]
    # the dataset's own env spec builds the same task
    recovered = dataset.recover_environment()
    assert recovered.unwrapped.fingerprint == block["fingerprint"]
    recovered.close()


@pytest.mark.slow  # 2 s; test_replay_episodes_load_back_equal_to_a_fresh_rollout is the fast round trip
def test_a_privileged_policy_gets_the_simulator_and_round_trips(minari_root, tmp_path):
    """A (tiny) oracle through a file spec: privileged, so it plans on task_info["env"]."""
    (tmp_path / "tiny_oracle.py").write_text(TINY_ORACLE)
    spec = f"{tmp_path / 'tiny_oracle.py'}:tiny"
    out = export_minari(TASK, spec, 2, seed=3, dataset_id="tests/tiny-oracle-v1")
    dataset = minari.load_dataset("tests/tiny-oracle-v1")
    assert dataset.storage.metadata["dexbench"]["config"]["privileged"] is True
    assert out.seeds == [3, 4]
    assert_same_episode(dataset[1], fresh_rollout(TASK, spec, 4))


def test_the_command_writes_refuses_to_overwrite_and_overwrites(tmp_path, capsys):
    root = tmp_path / "datasets"
    args = ["data", "export", "--format", "minari", "--task", TASK, "--policy", "zero",
            "--seed", "1", "--root", str(root)]
    assert main(args + ["--episodes", "2"]) == 0
    dataset_id = "dexbench/relocate-mustard/zero-v0"
    assert f"wrote {dataset_id}: 2 episodes" in capsys.readouterr().out
    path = root / dataset_id
    written = (path / "data" / "main_data.hdf5").stat().st_mtime_ns

    assert main(args + ["--episodes", "2"]) == 2
    err = capsys.readouterr().err
    assert "already exists" in err and "--overwrite" in err
    assert (path / "data" / "main_data.hdf5").stat().st_mtime_ns == written

    assert main(args + ["--episodes", "1", "--overwrite"]) == 0
    capsys.readouterr()
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("MINARI_DATASETS_PATH", str(root))
        dataset = minari.load_dataset(dataset_id)
        assert dataset.total_episodes == 1
        assert [int(m["seed"]) for m in dataset.storage.get_episode_metadata([0])] == [1]


def test_the_command_takes_only_the_minari_format(tmp_path, capsys):
    with pytest.raises(SystemExit):
        main(["data", "export", "--format", "hdf5", "--task", TASK, "--policy", "zero"])
    assert "invalid choice" in capsys.readouterr().err


def test_an_unknown_policy_spec_is_a_usage_error_and_writes_nothing(tmp_path, capsys):
    root = tmp_path / "datasets"
    assert main(["data", "export", "--format", "minari", "--task", TASK, "--policy", "nonsense",
                 "--episodes", "1", "--root", str(root)]) == 2
    assert "unknown policy spec 'nonsense'" in capsys.readouterr().err
    assert not root.exists()


@pytest.mark.parametrize("dataset_id", ["no spaces!", "dexbench/no-version"])
def test_a_bad_dataset_id_is_refused(minari_root, dataset_id):
    with pytest.raises(MinariExportError, match="not a Minari id"):
        export_minari(TASK, "zero", 1, dataset_id=dataset_id)


def test_a_failing_episode_names_its_seed_and_writes_nothing(minari_root, tmp_path):
    (tmp_path / "flaky.py").write_text(textwrap.dedent("""\
        import numpy as np


        class Flaky:
            def reset(self, task_info):
                self.seed, self.nu, self.k = task_info["seed"], task_info["action_space"].shape, 0

            def act(self, obs):
                self.k += 1
                if self.seed == 8 and self.k == 4:
                    raise RuntimeError("boom")
                return np.zeros(self.nu, np.float32)
        """))
    with pytest.raises(MinariExportError, match=r"episode 1 \(seed 8\).*boom.*no dataset was written"):
        export_minari(TASK, f"{tmp_path / 'flaky.py'}:Flaky", 3, seed=7, dataset_id="tests/flaky-v0")
    assert not (minari_root / "tests" / "flaky-v0").exists()


SMALL_ORACLE = """\
from dexbench.policies.oracle import OraclePolicy


def small():
    return OraclePolicy(samples=8, horizon=4)
"""


@pytest.mark.slow
def test_ten_oracle_episodes_export_and_the_first_equals_a_fresh_rollout(minari_root, tmp_path):
    """The acceptance check (issue 19): 10 episodes of the privileged oracle; the first equals a
    fresh oracle rollout of its seed (the oracle is seeded by the episode seed).

    CI runs the oracle with 8 samples over a 4-step horizon (the planner as shipped, a quarter of
    its rollouts: ~1.5 min); with the shipped settings (32 × 8) the same check took 805 s here
    and passed (docs/DATASETS.md)."""
    (tmp_path / "small_oracle.py").write_text(SMALL_ORACLE)
    spec = f"{tmp_path / 'small_oracle.py'}:small"
    t0 = time.perf_counter()
    out = export_minari(TASK, spec, 10, seed=0, dataset_id="dexbench/relocate-mustard/oracle-v0")
    exported = time.perf_counter() - t0
    assert out.dataset_id == "dexbench/relocate-mustard/oracle-v0" and out.episodes == 10
    dataset = minari.load_dataset(out.dataset_id)
    assert dataset.total_episodes == 10
    assert dataset.storage.metadata["dexbench"]["config"]["privileged"] is True
    assert_same_episode(dataset[0], fresh_rollout(TASK, spec, 0))
    print(f"10 oracle episodes exported in {exported:.1f} s")
