"""Leaderboard: validation of submissions (accepted, and each kind of rejection with its one-line
reason), rendering (README table, HTML page, plots), the committed baselines, and the page in
headless Chromium."""

from __future__ import annotations

import copy
import json
import os
import re
import shutil
import subprocess
import sys
from html.parser import HTMLParser
from pathlib import Path

import pytest
import yaml

import dexbench
import dexbench.suites
from dexbench.cli import main
from dexbench.evaluation import evaluate, write_json
from dexbench.leaderboard import build
from dexbench.leaderboard.render import README_BEGIN, README_END
from dexbench.leaderboard.validate import NO_PROVENANCE, Rejected, check_meta

REPO_ROOT = Path(__file__).resolve().parent.parent  # the checkout: its committed leaderboard/
CODE = Path(dexbench.__file__).resolve().parent.parent  # the code under test, for subprocesses
BASELINES = ("zero", "random", "replay")
BASELINE_SUITES = ("default", "dexycb-relocate-5")
TINY = {"name": "tiny", "version": 1, "description": "two fast tasks (test)", "requires": "none",
        "seed": 0, "episodes": 2,
        "tasks": ["DexBench/Relocate-mustard-v2", "DexBench/Track-mustard-v2"], "splits": {}}
META = {"name": "zero (test)", "authors": ["Test Author"], "policy_type": "state",
        "url": "https://example.org/zero"}


# ---------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    """A real `evaluate` run of the zero policy on a two-task suite (manifest in a temp dir)."""
    suites = tmp_path_factory.mktemp("suites")
    (suites / "tiny.json").write_text(json.dumps(TINY))
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(dexbench.suites, "SUITE_DIR", suites)
        suite = dexbench.suites.load_suite("tiny")
        result = evaluate(list(suite.tasks), "zero", suite.episodes, suite.seed, suite=suite)
    path = write_json(result, tmp_path_factory.mktemp("run") / "results.json")
    return suites, json.loads(path.read_text())


class Board:
    """A leaderboard folder ``root``; ``add(entry, edit, meta)`` files a copy of the tiny run as
    ``submissions/tiny/<entry>``, ``edit(results)`` changing it first."""

    def __init__(self, root: Path, results: dict) -> None:
        self.root, self.results = root, results

    def add(self, entry, edit=None, meta=None):
        data = copy.deepcopy(self.results)
        if edit is not None:
            edit(data)
        folder = self.root / "submissions" / "tiny" / entry
        folder.mkdir(parents=True)
        (folder / "results.json").write_text(json.dumps(data, indent=2))
        (folder / "meta.yaml").write_text(yaml.safe_dump(META if meta is None else meta))
        return folder


@pytest.fixture
def board(tiny_run, tmp_path, monkeypatch):
    """A `Board` holding the tiny run as ``submissions/tiny/zero``."""
    suites, results = tiny_run
    monkeypatch.setattr(dexbench.suites, "SUITE_DIR", suites)
    board = Board(tmp_path / "leaderboard", results)
    board.add("zero")
    return board


def _rejection(root: Path) -> str:
    result = build(root, check=True)  # validation only: the figures cost ~1.8 s a build
    assert len(result.rejected) == 1, result.rejected
    reason = result.rejected[0][1]
    assert "\n" not in reason
    return reason


# ---------------------------------------------------------------- accepted
def test_valid_submission_is_accepted_and_rendered(board):
    result = build(board.root)
    assert result.ok and not result.rejected
    (sub,) = result.accepted
    assert sub.suite == "tiny" and sub.entry == "zero" and len(sub.episodes) == 4
    assert sub.summary["overall"]["n_episodes"] == 4
    readme = (board.root / "README.md").read_text()
    assert README_BEGIN in readme and README_END in readme
    assert "[zero (test)](https://example.org/zero)" in readme and "### `tiny` v1" in readme
    page = (board.root / "index.html").read_text()
    assert 'data-suite="tiny"' in page and 'data-entry="zero"' in page
    assert re.findall(r"https?://[^\"'<> ]+", page) == ["https://example.org/zero"]  # no CDN
    assert build(board.root, check=True).ok  # a rebuild changes nothing
    if result.plots_skipped is None:
        assert sorted(p.name for p in result.plots) == ["tiny-metrics.png", "tiny-success.png"]
        assert all(p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for p in result.plots)


def test_readme_text_outside_the_markers_is_kept(board):
    build(board.root)
    readme = board.root / "README.md"
    readme.write_text("# Mine\n\nHand-written.\n\n" + readme.read_text().split("\n", 1)[1]
                      + "\nFooter.\n")
    board.add("zero2", meta={**META, "name": "another"})
    build(board.root)
    text = readme.read_text()
    assert text.startswith("# Mine\n\nHand-written.") and text.endswith("Footer.\n")
    assert "another" in text and text.count(README_BEGIN) == 1


def test_ranking_and_privileged_badge(board):
    def better(d):  # a consistent, better run: the summary recomputed like evaluate's
        from dexbench.evaluation import summarise

        for ep in d["episodes"]:
            ep["metrics"]["success"] = 1.0
        d["summary"] = json.loads(json.dumps(summarise(d["episodes"])).replace("NaN", "null"))
        d["config"]["env_kwargs"] = {"teleport_object": True}

    board.add("oracle", better, meta={**META, "name": "oracle", "policy_type": "privileged"})
    result = build(board.root)
    assert result.ok, result.rejected
    page = (board.root / "index.html").read_text()
    assert page.index('data-entry="oracle"') < page.index('data-entry="zero"')
    assert 'class="badge"' in page.split('data-entry="oracle"')[1].split("</tr>")[0]
    assert "| 1 | [oracle](https://example.org/zero) | **privileged** | 1.00" in \
        (board.root / "README.md").read_text()


def test_a_privileged_entry_may_run_the_first_seeds_only(board, monkeypatch):
    """An oracle may run the suite's first `PRIVILEGED_MIN_EPISODES` (here 1) seeds per task;
    its row says so. The same run as a state policy is rejected."""
    import dexbench.leaderboard.validate as validate
    from dexbench.evaluation import summarise

    monkeypatch.setattr(validate, "PRIVILEGED_MIN_EPISODES", 1)

    def first_seed(d):
        d["episodes"] = [e for e in d["episodes"] if e["seed"] == 0]
        d["config"]["episodes"] = 1
        d["summary"] = json.loads(json.dumps(summarise(d["episodes"])).replace("NaN", "null"))

    board.add("oracle", first_seed, meta={**META, "name": "oracle", "policy_type": "privileged"})
    result = build(board.root)
    assert result.ok, result.rejected
    (oracle,) = [s for s in result.accepted if s.entry == "oracle"]
    assert oracle.episodes_per_task == 1 and len(oracle.episodes) == 2
    assert "oracle](https://example.org/zero) *(first 1 seeds per task)*" in \
        (board.root / "README.md").read_text()
    assert ">1 seeds</span>" in (board.root / "index.html").read_text()
    monkeypatch.setattr(validate, "PRIVILEGED_MIN_EPISODES", 2)
    assert "(a privileged entry: at least its first 2)" in _rejection(board.root)


def test_fewer_seeds_are_rejected_for_a_state_policy(board, monkeypatch):
    import dexbench.leaderboard.validate as validate

    monkeypatch.setattr(validate, "PRIVILEGED_MIN_EPISODES", 1)
    board.add("short", lambda d: d["config"].__setitem__("episodes", 1))
    assert _rejection(board.root).startswith("the run has 1 episode(s) per task from seed 0")


def test_tables_without_matplotlib(board, monkeypatch):
    import dexbench.leaderboard.plots as plots

    monkeypatch.setattr(plots, "available", lambda: False)
    result = build(board.root)
    assert result.ok and result.plots == [] and "matplotlib" in result.plots_skipped
    assert "<img" not in (board.root / "index.html").read_text()


# ---------------------------------------------------------------- rejected
def test_hand_edited_summary_is_rejected(board):
    def edit(d):
        d["summary"]["tasks"]["DexBench/Relocate-mustard-v2"]["success"] = 0.5

    board.add("edited", edit)
    assert _rejection(board.root) == ("summary edited: Relocate-mustard-v2 success says 0.5, episodes "
                                 "give 0")


def test_edited_interval_and_edited_episode_are_rejected(board):
    def edit_ci(d):
        d["summary"]["overall"]["ci95"]["E_o_cm"][1] += 1e-6

    def edit_episode(d):  # the summary no longer matches the records
        d["episodes"][0]["metrics"]["E_o_cm"] = 1.0

    board.add("ci", edit_ci)
    assert _rejection(board.root).startswith("summary edited: overall E_o_cm 95% CI says")
    shutil.rmtree(board.root / "submissions" / "tiny" / "ci")
    board.add("episode", edit_episode)
    assert re.match(r"summary edited: Relocate-mustard-v2 E_o_cm says [\d.]+, episodes give "
                    r"[\d.]+$", _rejection(board.root))


def test_missing_episode_is_rejected(board):
    board.add("partial", lambda d: d["episodes"].pop(1))
    assert _rejection(board.root) == "missing 1 episode of 4 (e.g. Relocate-mustard-v2 seed 1)"


def test_wrong_suite_version_is_rejected(board):
    def edit(d):
        d["config"]["suite"]["version"] = 0

    board.add("old", edit)
    assert _rejection(board.root) == ("suite tiny v0, but the current manifest is v1: rerun the "
                                 "evaluation with this dexbench")


@pytest.mark.parametrize("edit, reason", [
    (lambda d: d["episodes"].__setitem__(1, d["episodes"][0]),
     "duplicate episode Relocate-mustard-v2 seed 0"),
    (lambda d: d["config"]["suite"].__setitem__("name", "tiny:some_split"),
     "the run is the split tiny:some_split: the leaderboard takes whole suites"),
    (lambda d: d["config"].__setitem__("seed", 5),
     "the run has 2 episode(s) per task from seed 5; suite tiny v1 asks for 2 from seed 0 "
     "(a privileged entry: at least its first 3)"),
    (lambda d: d["config"]["tasks"].pop(),
     "the run's tasks are not suite tiny v1's: 1 missing, 0 extra (e.g. DexBench/Track-mustard-v2)"),
    (lambda d: d["config"].__setitem__("env_kwargs", {"augment": True}),
     "env options augment change the task: the suite allows only reward, action_mode, "
     "render_mode, camera, width, height, obs_mode, obs_cameras, obs_size, n_points, points_frame"),
    (lambda d: d["config"].__setitem__("env_kwargs", {"teleport_object": True}),
     "env option teleport_object gives the policy privileged access: set policy_type: privileged"),
    (lambda d: d["config"].__setitem__("policy", "reference"),
     "policy 'reference' is a privileged oracle: set policy_type: privileged"),
    (lambda d: d["episodes"][2].update(error="policy.act raised", metrics={"success": 1.0}),
     "episode Track-mustard-v2 seed 0 failed (policy.act raised) but counts success 1"),
    (lambda d: d.pop("summary"), "results.json has no summary"),
    (lambda d: d["config"].__setitem__("tasks", [["not", "an", "id"]]),
     "malformed submission (TypeError: unhashable type: 'list')"),
])
def test_inconsistent_runs_are_rejected(board, edit, reason):
    board.add("bad", edit)
    assert _rejection(board.root) == reason


def test_submission_filed_under_another_suite_is_rejected(board):
    submissions = board.root / "submissions"
    shutil.copytree(submissions / "tiny" / "zero", submissions / "default" / "z")
    assert _rejection(board.root) == "the run is of suite 'tiny' but is filed under 'default'"


@pytest.mark.parametrize("meta, reason", [
    ({"name": "x", "authors": ["a"]}, "meta.yaml lacks policy_type"),
    ({**META, "policy_type": "rl"}, "policy_type 'rl' is not one of state, vision, privileged"),
    ({**META, "authors": []}, "authors must be a name or a list of names"),
    ({**META, "url": "javascript:alert(1)"}, "is not an http(s) address"),
    ({**META, "team": "x"}, "unknown keys team"),
    ("just a string", "must be a mapping"),
])
def test_bad_metadata_is_rejected(meta, reason):
    with pytest.raises(Rejected, match=re.escape(reason)):
        check_meta(meta)
    assert check_meta({**META, "authors": "One Author"})["authors"] == ["One Author"]


def test_cli_prints_one_line_per_rejection_and_exits_nonzero(board, capsys):
    board.add("edited", lambda d: d["summary"]["overall"].__setitem__("success", 0.9))
    board.add("partial", lambda d: d["episodes"].pop())
    assert main(["leaderboard", "build", "--root", str(board.root)]) == 1
    out, err = capsys.readouterr()
    assert "accepted  tiny/zero: success 0.00" in out
    lines = err.strip().splitlines()
    assert len(lines) == 2 and all(line.startswith("rejected  ") for line in lines)
    assert "edited: summary edited: overall success says 0.9, episodes give 0" in lines[0]
    assert "partial: missing 1 episode of 4 (e.g. Track-mustard-v2 seed 1)" in lines[1]
    assert 'data-entry="edited"' not in (board.root / "index.html").read_text()  # valid ones rendered
    assert main(["leaderboard", "build", "--root", str(board.root), "--check"]) == 1


# ---------------------------------------------------------------- provenance and fingerprints
FP_A, FP_B = "a" * 64, "b" * 64


def _fingerprints(**by_object):
    """An edit giving each task (by object-less short name, e.g. Track=FP_B) a fingerprint in its
    episode records and in config.provenance.tasks alike (as evaluate writes them)."""
    def edit(d):
        tasks = d["config"]["provenance"]["tasks"]
        for tid in tasks:
            fp = by_object.get(tid.split("/", 1)[1].split("-", 1)[0])
            tasks[tid] = {"fingerprint": fp, "object_mesh": "procedural" if fp else None}
            for ep in d["episodes"]:
                if ep["task_id"] == tid:
                    ep.update(tasks[tid])
    return edit


def test_submission_without_provenance_is_rejected(board, tmp_path):
    board.add("old", lambda d: d["config"].pop("provenance"))
    assert _rejection(board.root) == NO_PROVENANCE
    assert NO_PROVENANCE == ("no provenance in config: re-run dexbench evaluate with this version "
                             "(it records versions, CPU and task fingerprints)")
    # a copy of a committed baseline (they predate provenance) is rejected the same way
    root = tmp_path / "committed"
    shutil.copytree(REPO_ROOT / "leaderboard" / "submissions" / "default" / "replay",
                    root / "submissions" / "default" / "replay")
    data = json.loads((root / "submissions/default/replay/results.json").read_text())
    data["config"].pop("provenance", None)
    (root / "submissions/default/replay/results.json").write_text(json.dumps(data))
    assert _rejection(root) == NO_PROVENANCE


@pytest.mark.parametrize("field", ["cpu", "tasks", "packages.mujoco", "os"])
def test_submission_missing_a_provenance_field_is_rejected(board, field):
    def edit(d):
        prov = d["config"]["provenance"]
        if "." in field:
            prov["packages"].pop(field.split(".")[1])
        else:
            prov.pop(field)

    board.add("partial", edit)
    assert _rejection(board.root) == (f"provenance incomplete (no {field}): re-run dexbench "
                                      "evaluate with this version")


def test_changed_fingerprint_is_flagged_not_rejected(board):
    shutil.rmtree(board.root / "submissions" / "tiny" / "zero")
    board.add("replay", _fingerprints(Relocate=FP_A, Track=FP_A), meta={**META, "name": "replay"})
    board.add("same", _fingerprints(Relocate=FP_A, Track=FP_A), meta={**META, "name": "same"})
    board.add("changed", _fingerprints(Relocate=FP_A, Track=FP_B), meta={**META, "name": "changed"})
    board.add("unknown", _fingerprints(), meta={**META, "name": "unknown"})  # None: not flagged
    result = build(board.root)
    assert result.ok and len(result.accepted) == 4, result.rejected
    page = (board.root / "index.html").read_text()
    rows = {e: page.split(f'data-entry="{e}"')[1].split("</tr>")[0]
            for e in ("replay", "same", "changed", "unknown")}
    assert 'class="badge warn"' in rows["changed"] and "Track-mustard-v2" in rows["changed"]
    assert "Relocate-mustard-v2" not in rows["changed"].split("title=")[1].split(">")[0]
    assert all('class="badge warn"' not in rows[e] for e in ("replay", "same", "unknown"))
    readme = (board.root / "README.md").read_text()
    flagged = [line for line in readme.splitlines() if "fingerprint differs (" in line]
    assert len(flagged) == 1 and "[changed]" in flagged[0] and "(1 task)" in flagged[0]


def test_fingerprints_without_a_replay_entry_use_the_majority(board):
    from dexbench.leaderboard.render import fingerprint_flags

    shutil.rmtree(board.root / "submissions" / "tiny" / "zero")
    for entry, track in (("a", FP_A), ("b", FP_A), ("c", FP_B)):
        board.add(entry, _fingerprints(Relocate=FP_A, Track=track), meta={**META, "name": entry})
    result = build(board.root)
    assert fingerprint_flags(result.accepted) == {"c": ("DexBench/Track-mustard-v2",)}


def test_edited_task_provenance_is_rejected(board):
    def edit(d):
        _fingerprints(Relocate=FP_A, Track=FP_A)(d)
        d["config"]["provenance"]["tasks"]["DexBench/Track-mustard-v2"]["fingerprint"] = FP_B

    board.add("edited", edit)
    assert _rejection(board.root) == (f"config.provenance edited: Track-mustard-v2 fingerprint says "
                                      f"{FP_B}, its episodes give {FP_A}")


def test_edited_failure_count_is_rejected(board):
    board.add("edited", lambda d: d["summary"].__setitem__("failed_episodes", 3))
    assert _rejection(board.root) == "summary edited: failed_episodes says 3, episodes give 0"


def test_page_shows_versions(board):
    build(board.root)
    prov = board.results["config"]["provenance"]
    want = f"dexbench {prov['dexbench_version']}"
    if prov["git_commit"]:
        want += f" @{prov['git_commit'][:10]}"
    mujoco = f"mujoco {prov['packages']['mujoco']}"
    page = (board.root / "index.html").read_text().split('data-entry="zero"')[1]
    assert want in page and mujoco in page
    readme_row = next(line for line in (board.root / "README.md").read_text().splitlines()
                      if line.startswith("| 1 | [zero (test)]"))
    assert readme_row.rstrip(" |").endswith(mujoco) and want in readme_row


@pytest.mark.slow  # 6 s (a fresh interpreter builds the whole board); the fast suite checks the
# committed board in test_committed_leaderboard_is_valid_and_current_without_envs_or_data
def test_committed_submissions_with_provenance_validate_without_envs_or_data(tmp_path):
    """Copies of committed entries, given a provenance block where they predate it, validate from
    the files alone: no data root, and MuJoCo is never imported."""
    from dexbench.evaluation.provenance import describe

    root = tmp_path / "leaderboard"
    entries = []
    for suite in BASELINE_SUITES:
        for entry in ("zero", "replay"):  # (no physics errors: their n_failed predates them too)
            data = json.loads((REPO_ROOT / "leaderboard" / "submissions" / suite / entry
                               / "results.json").read_text())
            if data["config"]["suite"]["version"] != dexbench.suites.load_suite(suite).version:
                continue  # an entry of an older manifest: rejected for that, not tested here
            folder = root / "submissions" / suite / entry
            shutil.copytree(REPO_ROOT / "leaderboard" / "submissions" / suite / entry, folder)
            data["config"].setdefault("provenance", describe(data["config"]["tasks"]))
            (folder / "results.json").write_text(json.dumps(data))
            entries.append((suite, entry))
    if not entries:
        pytest.skip("every committed baseline is of an older suite manifest")
    code = ("import sys; from dexbench.leaderboard import build; "
            f"r = build({str(root)!r}); "
            "print(sorted((s.suite, s.entry) for s in r.accepted)); "
            "print(r.rejected); print('mujoco' in sys.modules)")
    accepted, rejected, mujoco = _fresh_interpreter_lines(code, tmp_path)
    assert accepted == str(sorted(entries)) and rejected == "[]" and mujoco == "False"


def _fresh_interpreter_lines(code: str, cwd) -> list[str]:
    """The output lines of ``code`` run in a fresh interpreter with no data root."""
    env = {**os.environ, "DEXBENCH_DATA": "", "PYTHONPATH": str(CODE)}
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                          timeout=120, cwd=cwd)
    assert proc.returncode == 0, proc.stderr
    return proc.stdout.strip().splitlines()


# ---------------------------------------------------------------- the committed leaderboard
def test_committed_leaderboard_is_valid_and_current_without_envs_or_data(tmp_path):
    """The baselines validate and README.md / index.html are what a build writes, from the
    committed files alone: no data root, and MuJoCo is never imported."""
    code = ("import sys; from dexbench.leaderboard import build; "
            f"r = build({str(REPO_ROOT / 'leaderboard')!r}, check=True); "
            "print(sorted((s.suite, s.entry) for s in r.accepted)); "
            "print(r.rejected, r.stale); print('mujoco' in sys.modules)")
    accepted, problems, mujoco = _fresh_interpreter_lines(code, tmp_path)
    expected = {(s, p) for s in BASELINE_SUITES for p in BASELINES}
    committed = {(d.parent.name, d.name)
                 for d in (REPO_ROOT / "leaderboard" / "submissions").glob("*/*") if d.is_dir()}
    assert expected <= committed
    assert accepted == str(sorted(committed))  # the baselines and every other committed entry
    assert problems == "[] []" and mujoco == "False"


# ---------------------------------------------------------------- the page in Chromium
class _Rows(HTMLParser):
    """(suite, entry, success cell text) of every table row."""

    def __init__(self) -> None:
        super().__init__()
        self.rows: list[list[str]] = []
        self._suite = self._cell = None

    def handle_starttag(self, tag, attrs):
        attrs = dict(attrs)
        if tag == "table":
            self._suite = attrs.get("data-suite")
        elif tag == "tr" and "data-entry" in attrs:
            self.rows.append([self._suite, attrs["data-entry"]])
        elif tag == "td" and self.rows:
            self._cell = ""

    def handle_data(self, data):
        if self._cell is not None:
            self._cell += data

    def handle_endtag(self, tag):
        if tag == "td" and self._cell is not None:
            self.rows[-1].append(self._cell.strip())
            self._cell = None


def _chromium(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    exe = shutil.which("chromium")
    flags = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
             "--disable-background-networking", "--disable-component-update", "--disable-sync",
             f"--user-data-dir={cwd / 'chromium-profile'}"]
    return subprocess.run([exe, *flags, *args], capture_output=True, text=True, timeout=180,
                          cwd=cwd)


@pytest.mark.slow  # a browser start (8 s): CI's slow step
@pytest.mark.skipif(shutil.which("chromium") is None,
                    reason="chromium is not installed (apt-get install chromium; .ci/run does)")
def test_page_in_headless_chromium(tmp_path):
    root = tmp_path / "leaderboard"
    shutil.copytree(REPO_ROOT / "leaderboard" / "submissions", root / "submissions")
    result = build(root)
    assert result.ok, result.rejected
    page = root / "index.html"
    dom = _chromium("--dump-dom", page.as_uri(), cwd=tmp_path)
    assert dom.returncode == 0, dom.stderr[-2000:]
    parser = _Rows()
    parser.feed(dom.stdout)
    rows = {(r[0], r[1]): r for r in parser.rows}
    want = {s.suite: s for s in result.accepted if s.entry == "replay"}
    for suite in BASELINE_SUITES:
        for entry in BASELINES:
            assert (suite, entry) in rows, f"{suite}/{entry} row missing from the rendered page"
        success = want[suite].summary["overall"]["success"]
        assert rows[(suite, "replay")][5].startswith(f"{success:.2f} [")  # the success cell

    # Sorting: clicking the success header twice orders the rows by success, descending.
    sorted_page = root / "sorted.html"
    sorted_page.write_text(page.read_text().replace("</body>", (
        "<script>document.querySelectorAll('table.board').forEach(function (t) {"
        " var th = t.tHead.rows[0].cells[3]; th.click(); th.click(); });</script></body>")))
    dom = _chromium("--dump-dom", sorted_page.as_uri(), cwd=tmp_path)
    parser = _Rows()
    parser.feed(dom.stdout)
    default = [float(r[5].split()[0]) for r in parser.rows if r[0] == "default"]
    assert default == sorted(default, reverse=True) and 'aria-sort="descending"' in dom.stdout

    shot = tmp_path / "leaderboard.png"
    proc = _chromium(f"--screenshot={shot}", "--window-size=1400,1000", page.as_uri(), cwd=tmp_path)
    assert proc.returncode == 0 and shot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", proc.stderr[-2000:]
    if os.environ.get("DEXBENCH_SCREENSHOT_DIR"):
        out = Path(os.environ["DEXBENCH_SCREENSHOT_DIR"])
        out.mkdir(parents=True, exist_ok=True)
        shutil.copy(shot, out / "leaderboard.png")
