"""Feasibility certificates: the privileged oracle solves a task, and its motion becomes a
``certified`` reference.

`certify` runs `OraclePolicy` on each task, up to ``attempts`` times with seeds ``seed``,
``seed + 1``, … until the task's own success metric (``Family.success_key``) is 1. Per task it
records success, every metric of the successful (else the best) attempt, the seeds tried, the
planner settings, the wall time, and — for a success — the achieved trajectory, saved as a
reference of source ``certified`` (see below).

Files (``out`` defaults to ``<cache>/certify/<name>``):

- ``out/certificates.jsonl``: one JSON line per finished task, appended and flushed as each task
  ends, so a killed run resumes (``resume=True``) without redoing finished tasks;
- ``<cache>/imported/certified/<object>__<reference>_certified.npz`` and that folder's
  ``index.json``: the certified references. They register like any imported reference:
  ``DexBench/Relocate-mustard-s01_20200709_143211_certified-v2``.

A certified reference is the oracle's episode: object poses and robot joints, keypoints and the
exact actuator controls (``robot_ctrl``) at every control step. The oracle runs the task's seed-0
episode as the suites define it (the default seeded start, `dexbench.tasks.starts`; ``env_kwargs``
can ask for another, e.g. ``{"start": "nominal"}``). Frame 0 keeps where that episode placed the
objects (the reset settles them from there exactly as in the original episode), and a certified
task's default start is its nominal one, so it starts from the same state, and `replay` — which
commands ``robot_ctrl`` — re-runs the same physics bit for bit.

`publish` writes the derived numbers (no trajectories) to ``dexbench/certificates/<name>.json``,
which is committed; `certificate_for` looks a task up there for the task card.
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from dexbench import paths
from dexbench.certificates import BUDGET_S  # 3 min per (task, start seed); re-exported
from dexbench.policies.oracle import OraclePolicy, OracleSettings
from dexbench.task_id import parse_task_id

CERTIFIED = "certified"
SUFFIX = "_certified"
CERTIFICATE_DIR = Path(__file__).parent / "certificates"  # = dexbench.certificates.CERTIFICATE_DIR
LOG_NAME = "certificates.jsonl"
FORMAT_VERSION = 1
#: Families whose certified episodes become references (the others' tasks build their reference
#: from a built-in one, so a certificate there is a feasibility record only).
REFERENCE_FAMILIES = ("Relocate", "Track")
#: The oracle's tuning split of the DexYCB-derived references (docs/CERTIFY.md): its settings
#: are chosen on subjects 01–03 only; 04–08 are held out and never tuned on. Independent of the
#: suites' seen/unseen splits.
TUNING_SUBJECTS = (1, 2, 3)
HELD_OUT_SUBJECTS = (4, 5, 6, 7, 8)


def oracle_split_tasks(split: str) -> list[str]:
    """The DexYCB-derived Relocate task ids on Adroit in the oracle's ``"tuning"`` or
    ``"held_out"`` split: those of the ``dexycb-relocate`` suite (references that rise 10 cm and
    rest when released), in its order."""
    from dexbench.errors import DexBenchError
    from dexbench.registry import list_tasks
    from dexbench.suites import load_suite

    subjects = {"tuning": TUNING_SUBJECTS, "held_out": HELD_OUT_SUBJECTS}.get(split)
    if subjects is None:
        raise DexBenchError(f"oracle split {split!r}: choose 'tuning' (subjects 01–03) or "
                            "'held_out' (04–08)")
    suite = load_suite("dexycb-relocate").tasks
    subject = {e.id: e.subject for e in list_tasks(family="Relocate", source="dexycb", hand="adroit")}
    tasks = [t for t in suite if subject.get(t) in subjects]
    if not tasks:
        raise DexBenchError(f"no DexYCB-derived Relocate task in the oracle's {split} split: "
                            "set DEXBENCH_DATA to the folder that holds dexycb_vividex/")
    return tasks


def certified_dir() -> Path:
    """Where certified references live: ``$DEXBENCH_CERTIFIED``, else
    ``<cache>/imported/certified`` (an imported-references folder, so they register)."""
    env = os.environ.get("DEXBENCH_CERTIFIED")
    return Path(env).expanduser() if env else paths.cache_dir() / "imported" / CERTIFIED


def certified_task_id(task_id: str) -> str:
    """The id of the task built on ``task_id``'s certified reference."""
    tid = parse_task_id(task_id)
    return str(tid.__class__(tid.family, tid.object, tid.reference + SUFFIX, tid.hand, tid.version))


# ---------------------------------------------------------------- one task
class _Recorder:
    """Wraps a witness (the oracle, or replay) for `run_episode` and keeps the robot joints and
    the controls it commanded at every control step (read from the env)."""

    privileged = True

    def __init__(self, policy: Any) -> None:
        self.policy = policy
        self.qpos: list[np.ndarray] = []
        self.ctrl: list[np.ndarray] = []

    def reset(self, info: dict[str, Any]) -> None:
        self.env = info["env"]
        self.policy.reset(info)

    def _keep(self) -> None:
        env = self.env
        self.qpos.append(env.data.qpos[env.index.robot_qpos].copy())
        self.ctrl.append(env.data.ctrl[env.index.actuators].copy())

    def act(self, obs: np.ndarray) -> np.ndarray:
        self._keep()  # the state this action starts from (and the control that led to it)
        return self.policy.act(obs)

    def trajectory(self) -> dict[str, np.ndarray]:
        self._keep()  # the final state
        return {"qpos": np.asarray(self.qpos), "ctrl": np.asarray(self.ctrl)}


def _episode(env: Any, policy: Any, seed: int) -> tuple[dict[str, Any], dict[str, Any]]:
    """One witness episode through the evaluator's own `run_episode` (so the record is the one
    ``dexbench evaluate --policy oracle`` gives), plus the trajectory arrays."""
    from dexbench.evaluation.episode import run_episode

    recorder = _Recorder(policy)
    record = run_episode(env, recorder, seed)
    if record["error"] is not None:
        raise RuntimeError(record["error"])
    return record, recorder.trajectory()


def _certified_reference(env: Any, trajectory: dict[str, Any], meta: dict[str, Any]):
    from dexbench.references.reference import Reference

    rec = env.episode_record()
    ref = env.reference
    object_pos = rec.object_pos.copy()
    object_quat = rec.object_quat.copy()
    # Frame 0: where the episode placed the objects before settling (its drawn start), so the
    # certified task's nominal start settles from there exactly as the episode did.
    object_pos[0], object_quat[0] = env.start_draw["object_pos"], env.start_draw["object_quat"]
    hand = env.hand.name
    return Reference(
        object_ids=ref.object_ids, object_pos=object_pos, object_quat=object_quat, fps=ref.fps,
        robot_qpos={hand: trajectory["qpos"]}, robot_keypoints={hand: rec.keypoints.copy()},
        robot_ctrl={hand: trajectory["ctrl"]}, pregrasp_step=int(ref.pregrasp_step), meta=meta,
    )


def certify_task(task_id: str, attempts: int = 3, settings: OracleSettings | None = None,
                 save: bool = True, index: bool = True,
                 env_kwargs: dict[str, Any] | None = None,
                 budget_s: float | None = BUDGET_S, replay: bool = True,
                 start_seeds: Sequence[int] = (0,), oracle_first: bool = False) -> dict[str, Any]:
    """Certify one task (see the module docstring). Never raises for a task's own failure: the
    certificate then has ``certified: False`` and ``error``. ``save`` writes the certified
    reference; ``index`` also rewrites the folder's index (one writer at a time). ``env_kwargs``
    go to ``gym.make`` (e.g. ``{"start": "nominal"}``).

    Each of ``start_seeds`` (the episode seeds: the suite's start draws) gets its own witnesses
    and budget: no oracle attempt starts once ``budget_s`` seconds of that seed have passed
    (None: no budget). ``replay``: the open-loop witnesses (`replay`, then `follow`: one episode
    each) are tried first, budget or not (a non-teleporting policy that passes the task is a
    witness too); ``oracle_first`` puts the oracle's first seed before them (its episode is
    `oracle_report`'s). ``attempts`` counts the oracle's seeds. The task is *witnessed* when at
    least 2 of 3 start seeds pass (k of n in general: k ≥ 2n/3); once that is out of reach the
    remaining start seeds are not run (``skipped_start_seeds``; they count in n as failed).
    ``certified`` and the certified reference are the first start seed's."""
    import gymnasium as gym

    import dexbench.registry  # noqa: F401 - registers the ids

    settings = settings or OracleSettings()
    t0 = time.perf_counter()
    cert: dict[str, Any] = {"task_id": task_id, "certified": False, "attempts": [],
                            "settings": settings.to_dict(), "error": None, "start_seeds": []}
    try:
        env = gym.make(task_id, **dict(env_kwargs or {})).unwrapped
        cert["object_asset"] = [o.source for o in env.task.objects]
        cert["fingerprint"] = env.fingerprint
        for i, start_seed in enumerate(start_seeds):
            passed = sum(r["certified"] for r in cert["start_seeds"])
            if i and 3 * (passed + len(start_seeds) - i) < 2 * len(start_seeds):
                cert["skipped_start_seeds"] = list(start_seeds[i:])  # 2 of 3 is out of reach
                break
            row = _certify_start_seed(env, settings, attempts, replay, budget_s, start_seed, cert,
                                      oracle_first)
            if i == 0:
                cert.update({k: row[k] for k in ("certified", "seed", "witness", "metrics", "steps")})
                cert["attempts"] = row["attempts"]
                # A success ends the seed's loop: the env's episode record is the certified one's.
                if cert["certified"] and save:
                    _save_reference(env, row, settings, cert, index)
        env.close()
    except Exception as exc:  # noqa: BLE001 - a broken task is a failed certificate, not a crash
        cert["error"] = f"{type(exc).__name__}: {exc}"
    k, n = sum(r["certified"] for r in cert["start_seeds"]), len(start_seeds)
    cert.update(witnessed_k=k, witnessed_n=n, witnessed=n > 0 and 3 * k >= 2 * n)
    cert["wall_time_s"] = time.perf_counter() - t0
    cert["env_kwargs"] = dict(env_kwargs or {})
    cert["over_budget"] = any(r["over_budget"] for r in cert["start_seeds"])
    return cert


def _certify_start_seed(env: Any, settings: OracleSettings, attempts: int, replay: bool,
                        budget_s: float | None, start_seed: int,
                        cert: dict[str, Any], oracle_first: bool = False) -> dict[str, Any]:
    """The witnesses of one start seed; its row is appended to ``cert["start_seeds"]`` (the
    trajectory, for the certified reference, stays out of it)."""
    t0 = time.perf_counter()
    row: dict[str, Any] = {"start_seed": start_seed, "attempts": []}
    _, record, trajectory, witness, seed = _try_witnesses(
        env, settings, attempts, replay, t0, budget_s, row, start_seed,
        first=cert if not cert["start_seeds"] else None, oracle_first=oracle_first)
    wall = time.perf_counter() - t0
    row.update(certified=record["metrics"]["success"] == 1.0, seed=seed, witness=witness,
               metrics=record["metrics"], steps=record["steps"], wall_time_s=round(wall, 1),
               over_budget=budget_s is not None and wall > budget_s)
    cert["start_seeds"].append(row)
    return {**row, "trajectory": trajectory}


def _save_reference(env: Any, row: dict[str, Any], settings: OracleSettings,
                    cert: dict[str, Any], index: bool) -> None:
    """Save the certified reference of the episode just run (Relocate and Track only)."""
    task_id = cert["task_id"]
    if parse_task_id(task_id).family not in REFERENCE_FAMILIES:
        return
    meta = {"source": CERTIFIED, "certified_from": task_id, "oracle_seed": row["seed"],
            "witness": row["witness"], "oracle_settings": settings.to_dict(),
            "object_asset": cert["object_asset"], "object_mesh": env.object_mesh,
            # scored against the certified task's own (human) goal, not the oracle's end state
            "human_goal": env.episode_goal.tolist()}
    cert["reference"] = str(save_certified(env, row["trajectory"], meta))
    cert["certified_task_id"] = certified_task_id(task_id)
    if index:
        index_certified()


def _witness_order(settings: OracleSettings, attempts: int, replay: bool,
                   oracle_first: bool = False) -> list[tuple[str, Any]]:
    """(witness, oracle seed) in the order they are tried: the open-loop witnesses (``replay``,
    then ``follow``: replay adapted to the object's start; one episode each, seconds), then the
    oracle's seeds. ``oracle_first``: the oracle's first seed leads (its episode is the one
    ``dexbench evaluate --policy oracle`` gives, for ``--json``)."""
    cheap = [("replay", None), ("follow", None)] if replay else []
    oracle = [("oracle", settings.seed + a) for a in range(attempts)]
    return oracle[:1] + cheap + oracle[1:] if oracle_first else cheap + oracle


def _witness_policy(witness: str, settings: OracleSettings, seed: Any) -> Any:
    from dexbench.policies.baselines import FollowReplayPolicy, ReplayPolicy

    if witness == "oracle":
        return OraclePolicy(settings, seed=seed)
    return FollowReplayPolicy() if witness == "follow" else ReplayPolicy()


def _try_witnesses(env: Any, settings: OracleSettings, attempts: int, replay: bool, t0: float,
                   budget_s: float | None, row: dict[str, Any], start_seed: int = 0,
                   first: dict[str, Any] | None = None, oracle_first: bool = False) -> tuple:
    """Run witnesses on the episode of ``start_seed`` until one passes the task (or the budget
    is spent); each attempt goes into ``row["attempts"]``, the first oracle record into
    ``first["first_record"]`` when given. Returns the best: (score, record, trajectory,
    witness, seed)."""
    best = None
    for witness, seed in _witness_order(settings, attempts, replay, oracle_first):
        # The open-loop witnesses always run; no oracle attempt starts after the budget (the
        # first always does).
        started = any(a["witness"] == "oracle" for a in row["attempts"])
        if (witness == "oracle" and started and budget_s is not None
                and time.perf_counter() - t0 >= budget_s):
            break
        record, trajectory = _episode(env, _witness_policy(witness, settings, seed), seed=start_seed)
        if witness == "oracle" and not started and first is not None:
            first["first_record"] = record  # = `dexbench evaluate --policy oracle`'s episode
        row["attempts"].append({"witness": witness, "seed": seed,
                                 "success": record["metrics"]["success"],
                                 "wall_time_s": record["wall_time_s"],
                                 "terminated_reason": record["terminated_reason"]})
        score = (record["metrics"]["success"], -record["metrics"].get("E_o_cm", math.inf))
        if best is None or score > best[0]:
            best = (score, record, trajectory, witness, seed)
        if record["metrics"]["success"] == 1.0:
            break
    return best


def save_certified(env: Any, trajectory: dict[str, Any], meta: dict[str, Any]) -> Path:
    """Write the certified reference of ``env``'s finished episode (`index_certified` lists it)."""
    tid = parse_task_id(env.task_id)
    name = f"{tid.object}__{tid.reference}{SUFFIX}.npz"
    return _certified_reference(env, trajectory, meta).save(certified_dir() / name)


def index_certified() -> Path:
    """Rewrite the certified folder's ``index.json`` from the references in it."""
    from dexbench.references.library import write_index

    folder = certified_dir()
    folder.mkdir(parents=True, exist_ok=True)
    rows = []
    for p in sorted(folder.glob(f"*__*{SUFFIX}.npz")):
        obj, name = p.stem.split("__", 1)
        rows.append({"file": p.name, "object": obj, "name": name, "source": CERTIFIED})
    return write_index(folder, rows)


# ---------------------------------------------------------------- many tasks
def read_log(path: Path) -> dict[str, dict[str, Any]]:
    """Finished certificates in a ``certificates.jsonl`` (a torn last line is ignored)."""
    out: dict[str, dict[str, Any]] = {}
    if path.is_file():
        for line in path.read_text().splitlines():
            try:
                cert = json.loads(line)
            except json.JSONDecodeError:
                continue
            out[cert["task_id"]] = cert
    return out


def _worker(args: tuple) -> dict[str, Any]:
    task_id, attempts, settings, env_kwargs, budget_s, start_seeds, oracle_first = args
    return certify_task(task_id, attempts, OracleSettings(**settings), index=False,
                        env_kwargs=env_kwargs, budget_s=budget_s, start_seeds=start_seeds,
                        oracle_first=oracle_first)


def certify(task_ids: Sequence[str], out: Path, attempts: int = 3,
            settings: OracleSettings | None = None, workers: int = 1, resume: bool = True,
            progress: Callable[[dict[str, Any]], None] | None = None,
            retry_failed: bool = False, env_kwargs: dict[str, Any] | None = None,
            budget_s: float | None = BUDGET_S,
            start_seeds: Sequence[int] = (0,),
            oracle_first: bool = False) -> dict[str, dict[str, Any]]:
    """Certify ``task_ids``, appending each certificate to ``out/certificates.jsonl`` as it ends
    (``env_kwargs``, ``budget_s``, ``start_seeds`` and ``oracle_first`` as in `certify_task`).

    With ``resume`` the tasks already in the log are skipped (``retry_failed``: but the ones not
    certified — with several start seeds, not witnessed — run again, e.g. with more
    ``attempts``); otherwise the log starts afresh.
    ``workers`` > 1 runs tasks in spawned processes; each oracle still uses every core for its
    rollouts (``settings.threads``), so on 2 cores ``workers=1`` is fastest.
    """
    settings = settings or OracleSettings()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    log = out / LOG_NAME
    if not resume and log.exists():
        log.unlink()
    done = read_log(log)
    if retry_failed:
        passed = "witnessed" if len(start_seeds) > 1 else "certified"
        done = {t: c for t, c in done.items() if c.get(passed)}
    todo = [t for t in dict.fromkeys(task_ids) if t not in done]
    if callable(getattr(progress, "begin", None)):
        progress.begin(len(done) + len(todo), [_as_record(done[t]) for t in done if t in task_ids])

    def finished(cert: dict[str, Any]) -> None:
        with open(log, "a") as f:
            f.write(json.dumps(_jsonable(cert), sort_keys=True) + "\n")
            f.flush()
        done[cert["task_id"]] = cert
        if cert.get("reference"):
            index_certified()
        if progress is not None:
            progress(_as_record(cert))

    jobs = [(t, attempts, settings.to_dict(), dict(env_kwargs or {}), budget_s, tuple(start_seeds),
             oracle_first) for t in todo]
    if workers <= 1:
        for job in jobs:
            finished(_worker(job))
    else:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor, as_completed

        with ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn")) as pool:
            for fut in as_completed([pool.submit(_worker, job) for job in jobs]):
                finished(fut.result())
    if callable(getattr(progress, "end", None)):
        progress.end()
    return {t: done[t] for t in task_ids if t in done}


def _as_record(cert: dict[str, Any]) -> dict[str, Any]:
    """A certificate in the shape `ConsoleProgress` prints."""
    metrics = dict(cert.get("metrics") or {})
    metrics["success"] = 1.0 if cert.get("certified") else 0.0
    return {"task_id": cert["task_id"], "seed": cert.get("seed", 0), "steps": cert.get("steps", 0),
            "terminated_reason": f"{len(cert.get('attempts', []))} attempt(s), "
                                 f"{cert.get('wall_time_s', 0.0):.0f} s",
            "metrics": metrics, "error": cert.get("error")}


def _jsonable(obj: Any) -> Any:
    from dexbench.evaluation.jsonio import to_jsonable

    return to_jsonable(obj)


# ---------------------------------------------------------------- as an evaluation report
def oracle_report(task_ids: Sequence[str], certificates: dict[str, dict[str, Any]],
                  suite: Any = None) -> dict[str, Any]:
    """The report ``dexbench evaluate --policy oracle`` (seed 0, one episode per task) would
    write for ``task_ids``, from the certificates' first attempts — the same episodes (the
    oracle is seeded by (settings seed, episode seed) and attempt 0 is settings seed 0).

    Only default-settings certificates qualify; a task without one raises `ValueError`."""
    from dexbench.evaluation.runner import make_report, run_config
    from dexbench.evaluation.task_ids import normalise_task_ids

    ids = normalise_task_ids(task_ids)
    default = OracleSettings().to_dict()
    records = []
    for tid in ids:
        cert = certificates.get(tid)
        if cert is None or "first_record" not in cert:
            raise ValueError(f"{tid}: no certificate with a first oracle attempt: certify it with "
                             "`--json` (oracle_first=True: the oracle's seed 0 before replay and "
                             "follow)")
        if cert.get("settings") != default:
            raise ValueError(f"{tid}: certified with non-default oracle settings; `--policy "
                             "oracle` means the defaults: re-certify without overrides")
        records.append(cert["first_record"])
    return make_report(run_config(ids, "oracle", 1, 0, {}, suite, None), records)


# ---------------------------------------------------------------- committed summaries
SUMMARY_METRICS = ("success", "SR10", "SR3", "final_distance_cm", "E_o_cm", "E_h_cm", "SR_o", "SR_h",
                   "max_lift_cm", "ADD_AUC")


def publish(name: str, certificates: Iterable[dict[str, Any]], path: Path | None = None) -> Path:
    """Write ``path`` (default ``CERTIFICATE_DIR/<name>.json``): per task, derived numbers only
    (no trajectories)."""
    tasks = {}
    settings = None
    for cert in certificates:
        metrics = cert.get("metrics") or {}
        settings = settings or cert.get("settings")
        tasks[cert["task_id"]] = {
            "certified": bool(cert.get("certified")),
            "seed": cert.get("seed"),
            "witness": cert.get("witness"),
            "witnessed": f"{cert.get('witnessed_k', int(bool(cert.get('certified'))))}/"
                         f"{cert.get('witnessed_n', 1)}",
            "attempts": len(cert.get("attempts", [])),
            "start_seeds": [{"start_seed": r["start_seed"], "passed": bool(r["certified"]),
                             "witness": r["witness"] if r["certified"] else None,
                             "wall_time_s": r.get("wall_time_s")}
                            for r in cert.get("start_seeds", [])],
            "skipped_start_seeds": cert.get("skipped_start_seeds", []),
            "witnesses_tried": [w for w in ("replay", "follow", "oracle") if any(
                a.get("witness") == w for r in cert.get("start_seeds", []) for a in r["attempts"])],
            "env_kwargs": cert.get("env_kwargs", {}),
            "over_budget": cert.get("over_budget"),
            "wall_time_s": round(float(cert.get("wall_time_s", math.nan)), 1),
            "object_asset": cert.get("object_asset"),
            "fingerprint": cert.get("fingerprint"),
            "metrics": {k: round(float(metrics[k]), 4) for k in SUMMARY_METRICS
                        if k in metrics and metrics[k] is not None},
            "error": cert.get("error"),
        }
    n = len(tasks)
    doc = {"format_version": FORMAT_VERSION, "name": name, "oracle_settings": settings,
           "certified": sum(t["certified"] for t in tasks.values()), "tasks_total": n,
           "tasks": dict(sorted(tasks.items()))}
    path = Path(path) if path is not None else CERTIFICATE_DIR / f"{name}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(_jsonable(doc), indent=1, sort_keys=False) + "\n")
    return path


def certificate_for(task_id: str, directory: Path | None = None) -> dict[str, Any] | None:
    """The committed certificate of ``task_id`` (`dexbench.certificates.certificate_for`, in
    ``directory``, default `CERTIFICATE_DIR`)."""
    from dexbench.certificates import certificate_for as lookup

    return lookup(task_id, directory or CERTIFICATE_DIR)
