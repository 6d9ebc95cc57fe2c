"""Hostile leaderboard submissions (issue 14): a privileged run filed as ``state``, null or
non-finite successes and metrics, deep or huge files, markup in the metadata and provenance,
symlinks; and a bounded fuzz of the validator. Each case asserts its outcome: the one-line
reason a submission is rejected with, or what an accepted one shows.

The results files are built by hand (`run_config` + `make_report` over hand-written episode
records: the code `dexbench evaluate` writes them with) on a two-task suite; only the privilege
cases run real (one-episode) evaluations.
"""

from __future__ import annotations

import copy
import json
import re
import shutil
import textwrap
from pathlib import Path

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import dexbench.suites
from dexbench.errors import DexBenchError
from dexbench.evaluation import evaluate, summarise, to_jsonable, write_json
from dexbench.evaluation.runner import make_report, run_config
from dexbench.evaluation.summary import columns_for
from dexbench.leaderboard import build
from dexbench.leaderboard import validate as validate_mod
from dexbench.leaderboard.render import boards, markdown, page
from dexbench.leaderboard.validate import Rejected, load_submission

TASKS = ["DexBench/Relocate-mustard-v2", "DexBench/Track-mustard-v2"]
TINY = {"name": "tiny", "version": 1, "description": "two tasks (hostile tests)", "requires": "none",
        "seed": 0, "episodes": 2, "tasks": TASKS, "splits": {}}
ONE = {**TINY, "name": "one", "episodes": 1, "tasks": TASKS[:1]}
META = {"name": "test entry", "authors": ["A. Author"], "policy_type": "state",
        "url": "https://example.org/entry"}
PRIVILEGED_FILE = textwrap.dedent('''
    import numpy as np

    class Peek:
        privileged = True  # so the evaluator hands it task_info["env"]

        def reset(self, task_info):
            self.n = task_info["env"].action_space.shape[0]

        def act(self, obs):
            return np.zeros(self.n, dtype=np.float32)
''').strip() + "\n"


# ---------------------------------------------------------------- fixtures
def _record(tid: str, seed: int, success: float = 0.0) -> dict:
    metrics = {key: 0.5 for key in columns_for([tid])}
    metrics["success"] = success
    return {"task_id": tid, "seed": seed, "steps": 10, "return": 1.0, "wall_time_s": 0.1,
            "terminated_reason": "horizon", "metrics": metrics, "error": None,
            "fingerprint": None, "object_mesh": None}


def _resummarise(data: dict) -> None:
    """The summary recomputed after an edit of the episodes (a consistent file)."""
    data["summary"] = to_jsonable(summarise(data["episodes"]))


@pytest.fixture(scope="module")
def suites(tmp_path_factory):
    """The suite manifests ``tiny`` and ``one`` (SUITE_DIR patched for this module)."""
    folder = tmp_path_factory.mktemp("suites")
    for manifest in (TINY, ONE):
        (folder / f"{manifest['name']}.json").write_text(json.dumps(manifest))
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(dexbench.suites, "SUITE_DIR", folder)
        yield folder


@pytest.fixture(scope="module")
def results(suites) -> dict:
    """A valid hand-built results file of suite ``tiny`` (policy ``zero``)."""
    from dexbench.policies import ZeroPolicy

    records = [_record(t, s) for t in TASKS for s in (0, 1)]
    config = run_config(TASKS, "zero", 2, 0, {}, {"name": "tiny", "version": 1}, ZeroPolicy())
    return to_jsonable(make_report(config, records))


class Board:
    """A leaderboard root; ``add`` files a submission and returns its folder."""

    def __init__(self, root: Path, results: dict) -> None:
        self.root, self.results = root, results

    def add(self, entry: str = "entry", edit=None, meta=None, suite: str = "tiny",
            data: dict | None = None, raw: str | None = None) -> Path:
        folder = self.root / "submissions" / suite / entry
        folder.mkdir(parents=True)
        data = copy.deepcopy(self.results if data is None else data)
        if edit is not None:
            edit(data)
        (folder / "results.json").write_text(raw if raw is not None else json.dumps(data))
        (folder / "meta.yaml").write_text(yaml.safe_dump(META if meta is None else meta))
        return folder


@pytest.fixture
def board(results, tmp_path, monkeypatch) -> Board:
    """An empty leaderboard root (its builds write no figures: `test_markup...` draws them)."""
    import dexbench.leaderboard.plots as plots

    monkeypatch.setattr(plots, "available", lambda: False)
    return Board(tmp_path / "leaderboard", results)


def rejected(folder: Path) -> str:
    """The one-line reason ``folder``'s submission is rejected with."""
    with pytest.raises(Rejected) as err:
        load_submission(folder)
    reason = str(err.value)
    assert "\n" not in reason and len(reason) <= validate_mod.MAX_REASON_CHARS
    return reason


def test_the_hand_built_file_is_accepted(board):
    sub = load_submission(board.add())
    assert sub.summary["overall"]["n_episodes"] == 4 and sub.config["privileged"] is False


# ---------------------------------------------------------------- privilege
@pytest.fixture(scope="module")
def privileged_runs(suites, tmp_path_factory):
    """Real one-episode runs of suite ``one``: the oracle by its module path (its planner stubbed
    out: the episode fails at step 0, recorded), and a 10-line file declaring privileged."""
    from dexbench.policies.oracle import OraclePolicy

    folder = tmp_path_factory.mktemp("policies")
    (folder / "peek.py").write_text(PRIVILEGED_FILE)
    assert len(PRIVILEGED_FILE.splitlines()) <= 10
    suite = dexbench.suites.load_suite("one")
    runs = {}
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(OraclePolicy, "act", lambda self, obs: (_ for _ in ()).throw(
            RuntimeError("stub: the test does not plan")))
        for name, spec in (("oracle", "dexbench.policies.oracle:OraclePolicy"),
                           ("peek", f"{folder / 'peek.py'}:Peek")):
            result = evaluate(list(suite.tasks), spec, 1, 0, suite=suite)
            runs[name] = json.loads(write_json(result, folder / f"{name}.json").read_text())
    return runs


@pytest.mark.parametrize("name", ["oracle", "peek"])
def test_a_privileged_run_is_recorded_whatever_its_spec(privileged_runs, name):
    run = privileged_runs[name]
    assert run["config"]["privileged"] is True
    (episode,) = run["episodes"]
    if name == "oracle":  # the stubbed planner: a recorded failed episode
        assert episode["terminated_reason"] == "policy_error" and "stub" in episode["error"]
        assert episode["metrics"]["success"] == 0.0
    else:
        assert episode["error"] is None and episode["steps"] > 0


@pytest.mark.parametrize("name", ["oracle", "peek"])
def test_a_privileged_run_filed_as_state_is_rejected(board, privileged_runs, name):
    folder = board.add(name, suite="one", data=privileged_runs[name])
    if name == "oracle":  # a built-in oracle's module path: named as such
        assert rejected(folder) == ("policy 'dexbench.policies.oracle:OraclePolicy' is a privileged "
                                    "oracle: set policy_type: privileged")
    else:  # any other spec: the recorded privilege
        assert re.fullmatch(r"the run is privileged \(config\.privileged: policy '.*' got the "
                            r"simulator or a privileged env option\): set policy_type: privileged",
                            rejected(folder))
    shutil.rmtree(folder)
    board.add(name, suite="one", data=privileged_runs[name],
              meta={**META, "policy_type": "privileged"})
    result = build(board.root)
    assert result.ok, result.rejected
    page = (board.root / "index.html").read_text()
    assert 'title="uses privileged information">privileged</span>' in page
    assert "| **privileged** |" in (board.root / "README.md").read_text()


@pytest.mark.parametrize("edit, reason", [
    (lambda d: d["config"].update(policy="dexbench.policies.oracle:OraclePolicy"),
     "policy 'dexbench.policies.oracle:OraclePolicy' is a privileged oracle: set policy_type: "
     "privileged"),
    (lambda d: d["config"].update(policy="oracle\u200b"),
     "config.policy 'oracle\\u200b' has an invisible or non-printable character: dexbench "
     "evaluate refuses such specs, so the run was edited"),
    (lambda d: d["config"].update(privileged="yes"), "config.privileged is 'yes', not true/false"),
    (lambda d: d["config"].update(privileged=True),
     "the run is privileged (config.privileged: policy 'zero' got the simulator or a privileged "
     "env option): set policy_type: privileged"),
    (lambda d: d["config"].update(policy=["oracle"]),
     "config.policy is a list, not a policy spec string"),
])
def test_edited_privilege_is_rejected(board, edit, reason):
    assert rejected(board.add(edit=edit)) == reason


def test_an_old_config_without_the_field_is_privileged_by_its_name(board):
    def edit(d):
        d["config"].pop("privileged")
        d["config"]["policy"] = "reference"

    assert rejected(board.add(edit=edit)) == ("policy 'reference' is a privileged oracle: set "
                                              "policy_type: privileged")
    assert load_submission(board.add("ok", edit=lambda d: d["config"].pop("privileged")))


# ---------------------------------------------------------------- successes and metrics
def _episode(i: int, record: dict | None = None, **metrics):
    """An edit of episode ``i``'s record and metrics, the summary recomputed."""
    def edit(d):
        d["episodes"][i].update(record or {})
        d["episodes"][i]["metrics"].update(metrics)
        _resummarise(d)
    return edit


@pytest.mark.parametrize("edit, reason", [
    (_episode(1, success=None),
     "episode Relocate-mustard-v2 seed 1: success is null: every episode counts (0 for a failed "
     "one)"),
    (_episode(1, success=None, record={"error": "policy.act raised"}),
     "episode Relocate-mustard-v2 seed 1: success is null: every episode counts (0 for a failed "
     "one)"),
    (lambda d: (d["episodes"][3]["metrics"].pop("success"), _resummarise(d)),
     "episode Track-mustard-v2 seed 1: success is missing: every episode counts (0 for a failed "
     "one)"),
    (_episode(0, success=1.0, record={"terminated_reason": "physics_error"}),
     "episode Relocate-mustard-v2 seed 0 failed (physics_error) but counts success 1"),
    (_episode(0, success=1.5), "episode Relocate-mustard-v2 seed 0: success 1.5 is outside [0, 1]"),
    (_episode(0, success=True),
     "episode Relocate-mustard-v2 seed 0: metric 'success' is not a finite number or null"),
    (_episode(2, E_o_cm="12"),
     "episode Track-mustard-v2 seed 0: metric 'E_o_cm' is not a finite number or null"),
    (lambda d: d["episodes"][0].update(seed=True),
     "episode record 0 is malformed (needs task_id, seed, metrics, error; error, "
     "terminated_reason, fingerprint, object_mesh text or null)"),
    (lambda d: d["episodes"][3].update(fingerprint=["a"]),
     "episode record 3 is malformed (needs task_id, seed, metrics, error; error, "
     "terminated_reason, fingerprint, object_mesh text or null)"),
])
def test_bad_successes_and_metrics_are_rejected(board, edit, reason):
    assert rejected(board.add(edit=edit)) == reason


def test_nulling_the_failed_episodes_does_not_inflate_the_score(board):
    """The probe: failed episodes' success nulled and the summary recomputed (1.00, rank 1)."""
    def edit(d):
        d["episodes"][0]["metrics"]["success"] = 1.0
        for ep in d["episodes"][1:]:
            ep["error"], ep["metrics"]["success"] = "policy.act raised", None
        _resummarise(d)

    assert rejected(board.add(edit=edit)).endswith("success is null: every episode counts (0 for "
                                                   "a failed one)")


def test_a_recorded_failed_episode_is_accepted(board):
    def edit(d):
        ep = d["episodes"][1]
        ep.update(error="policy.act raised RuntimeError at step 0: boom",
                  terminated_reason="policy_error", steps=0)
        ep["metrics"] = {k: (0.0 if k == "success" else None) for k in ep["metrics"]}
        _resummarise(d)

    sub = load_submission(board.add(edit=edit))
    assert sub.summary["overall"]["n_failed"] == 1 and sub.summary["failed_episodes"] == 1


@pytest.mark.parametrize("old, new, reason", [
    ('"success": 0.0', '"success": NaN', "NaN is not a JSON number (write null)"),
    ('"success": 0.0', '"success": 1e999', "1e999 overflows a float (write null or a finite number)"),
    ('"E_o_cm": 0.5', '"E_o_cm": -Infinity', "-Infinity is not a JSON number (write null)"),
    ('"seed": 0', '"seed": 1' + "0" * 40, "integer 100000000000... has more than 20 digits"),
])
def test_non_finite_numbers_in_the_file_are_rejected(board, results, old, new, reason):
    raw = json.dumps(results)
    assert old in raw
    assert rejected(board.add(raw=raw.replace(old, new, 1))) == (f"results.json is not valid JSON "
                                                                  f"({reason})")


# ---------------------------------------------------------------- depth and size
def test_a_deeply_nested_file_is_rejected_without_recursion_error(board, results):
    deep = json.dumps(results)[:-1] + ', "x": ' + "[" * 200_000 + "]" * 200_000 + "}"
    assert rejected(board.add(raw=deep)) == ("results.json is nested 200001 deep, over the 64 "
                                              "limit: submit the file `dexbench evaluate --json` "
                                              "wrote")
    # brackets inside strings do not count
    assert load_submission(board.add("strings", edit=lambda d: d["config"].update(
        note="[" * 1000)))


def test_a_deep_meta_yaml_and_an_oversized_file_are_rejected(board, monkeypatch):
    folder = board.add()
    (folder / "meta.yaml").write_text("[" * 1000)
    assert rejected(folder).startswith("meta.yaml is not valid YAML (")
    monkeypatch.setattr(validate_mod, "MAX_RESULTS_BYTES", 1000)
    folder = board.add("big")
    size = (folder / "results.json").stat().st_size
    assert rejected(folder) == (f"results.json is {size} bytes, over the 1000-byte limit: submit "
                                "what `dexbench evaluate --json` wrote and a short meta.yaml")


# ---------------------------------------------------------------- markup
HOSTILE_NAME = "<script>alert(1)</script> *bold* [x](javascript:y) | `code` $\\frac"


@pytest.mark.filterwarnings("ignore:Tight layout not applied")
def test_markup_in_submitted_strings_is_shown_as_text(board, monkeypatch):
    import dexbench.leaderboard.plots as plots

    monkeypatch.undo()  # (the board's "no figures"): a '$' in a name must not start mathtext

    def edit(d):
        d["config"]["policy"] = "evil`|<b>x</b>.py:P"
        d["config"]["provenance"]["dexbench_version"] = "<img src=x onerror=alert(1)>"

    board.add(edit=edit, meta={**META, "name": HOSTILE_NAME, "authors": ["<i>me</i>"],
                               "description": '"><script>alert(2)</script>'})
    result = build(board.root)
    assert result.ok, result.rejected
    assert bool(result.plots) == plots.available()
    readme = (board.root / "README.md").read_text()
    row = next(line for line in readme.splitlines() if line.startswith("| 1 |"))
    assert "<script>" not in readme and "<img" not in readme and "<b>" not in row.split("``")[0]
    assert ("[&lt;script&gt;alert(1)&lt;/script&gt; \\*bold\\* \\[x\\](javascript:y) \\| \\`code\\` "
            "$\\\\frac](https://example.org/entry)") in row
    assert "``evil`\\|<b>x</b>.py:P``" in row  # a code span: shown as text
    header = next(line for line in readme.splitlines() if line.startswith("| # |"))
    cells = re.compile(r"(?<!\\)\|")
    assert len(cells.findall(row)) == len(cells.findall(header))  # no pipe broke out
    page = (board.root / "index.html").read_text()
    assert page.count("<script>") == 1 and "<img src=x" not in page and "<i>me" not in page
    assert "&lt;script&gt;alert(1)" in page and "&quot;&gt;&lt;script&gt;alert(2)" in page


@pytest.mark.parametrize("url", [
    "https://example.org/a) [b](javascript:c",
    'https://example.org/"onmouseover="alert(1)',
    "https://exa mple.org/",
    "https://example.org/<x>",
    "https://example.org/`x`",
    "https://example.org/\\x",
    "https://example.org/a|b",
    "https://example.org/a\nb",
    "ftp://example.org/",
    "https:///nohost",
])
def test_urls_with_markup_characters_are_rejected(board, url):
    reason = rejected(board.add(meta={**META, "url": url}))
    assert reason.startswith("meta.yaml: url ") and reason.endswith(
        "is not an http(s) address without spaces, quotes, <>, ()[] or backticks: give a plain "
        "https:// link or none")


def test_plain_urls_and_text_are_accepted(board):
    meta = {**META, "url": "http://ok.example:8080/p-a_t~h/x.html?q=1&r=a%20b#frag",
            "name": "Ünïcödé — policy (v2)", "description": "two\nlines"}
    assert load_submission(board.add(meta=meta)).meta["url"] == meta["url"]


@pytest.mark.parametrize("meta, reason", [
    ({**META, "name": "replay\u202e"}, "meta.yaml: name has a control or bidi character U+202E: "
                                       "remove it"),
    ({**META, "authors": ["a\x00b"]}, "meta.yaml: authors has a control or bidi character U+0000: "
                                      "remove it"),
    ({**META, "name": "x" * 500}, "meta.yaml: name is 500 characters, over 120: shorten it"),
])
def test_control_characters_and_long_text_are_rejected(board, meta, reason):
    assert rejected(board.add(meta=meta)) == reason


# ---------------------------------------------------------------- symlinks
def test_symlinked_submissions_are_rejected(board, tmp_path):
    outside = board.add("real", suite="elsewhere")  # a valid folder, then linked from tiny/
    moved = tmp_path / "outside"
    shutil.move(outside, moved)
    tiny = board.root / "submissions" / "tiny"
    tiny.mkdir(parents=True)
    (tiny / "linked").symlink_to(moved, target_is_directory=True)
    folder = board.add("files")
    for name in ("results.json", "meta.yaml"):
        (moved / f"{name}.copy").write_bytes((folder / name).read_bytes())
    (folder / "results.json").unlink()
    (folder / "results.json").symlink_to(moved / "results.json.copy")
    meta_only = board.add("meta")
    (meta_only / "meta.yaml").unlink()
    (meta_only / "meta.yaml").symlink_to(folder / "meta.yaml")
    result = build(board.root)
    assert dict((p.name, r) for p, r in result.rejected) == {
        "linked": "submissions/tiny/linked is a symlink: commit the files themselves",
        "files": "submissions/tiny/files/results.json is a symlink: commit the files themselves",
        "meta": "submissions/tiny/meta/meta.yaml is a symlink: commit the files themselves",
    }
    assert not result.accepted


def test_a_symlinked_suite_folder_and_outputs(board, tmp_path):
    board.add()
    elsewhere = tmp_path / "elsewhere"
    shutil.move(board.root / "submissions" / "tiny", elsewhere)
    (board.root / "submissions" / "tiny").symlink_to(elsewhere, target_is_directory=True)
    result = build(board.root)
    assert [r for _, r in result.rejected] == ["submissions/tiny is a symlink: commit the files "
                                               "themselves"]
    target = tmp_path / "victim.md"
    target.write_text("not the leaderboard's")
    (board.root / "README.md").unlink()  # (the build above wrote one)
    (board.root / "README.md").symlink_to(target)
    with pytest.raises(DexBenchError, match=r"README\.md is a symlink: the build writes only real "
                                            r"files under"):
        build(board.root)
    assert target.read_text() == "not the leaderboard's"


# ---------------------------------------------------------------- fuzz
JSON_VALUES = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner,
                                                                max_size=4),
    max_leaves=12)


def _paths(value, prefix=()):
    """Every path (keys/indices) into ``value``."""
    yield prefix
    items = value.items() if isinstance(value, dict) else (
        enumerate(value) if isinstance(value, list) else ())
    for key, sub in items:
        yield from _paths(sub, (*prefix, key))


@pytest.fixture(scope="module")
def fuzz_folder(suites, tmp_path_factory) -> Path:
    """A submission folder with a valid meta.yaml; each fuzz example writes its results.json."""
    folder = tmp_path_factory.mktemp("fuzz") / "submissions" / "tiny" / "fuzz"
    folder.mkdir(parents=True)
    (folder / "meta.yaml").write_text(yaml.safe_dump(META))
    return folder


def _verdict(folder: Path, raw: str) -> None:
    """Load ``raw`` as ``folder``'s results.json: `Rejected` with one line, or accepted and
    rendered; nothing else."""
    (folder / "results.json").write_text(raw)
    try:
        sub = load_submission(folder)
    except Rejected as exc:
        assert "\n" not in str(exc)
        return
    boards_ = boards([sub])
    assert markdown(boards_) and page(boards_, {})


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(value=JSON_VALUES)
def test_fuzz_any_json_is_accepted_or_rejected(fuzz_folder, value):
    _verdict(fuzz_folder, json.dumps(value))


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_fuzz_a_valid_file_with_one_part_replaced(fuzz_folder, results, data):
    doc = copy.deepcopy(results)
    path = data.draw(st.sampled_from(sorted((p for p in _paths(doc) if p), key=repr)), label="path")
    parent = doc
    for key in path[:-1]:
        parent = parent[key]
    if data.draw(st.booleans(), label="delete") and isinstance(parent, dict):
        del parent[path[-1]]
    else:
        parent[path[-1]] = data.draw(JSON_VALUES, label="value")
    _verdict(fuzz_folder, json.dumps(doc))
