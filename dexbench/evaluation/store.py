"""The results store: one SQLite file (WAL mode) holding evaluation runs and their episodes.

Schema (`SCHEMA`)::

    runs(run_id INTEGER PRIMARY KEY, created TEXT (UTC ISO 8601), dexbench_version TEXT,
         suite_name TEXT NULL, suite_version INTEGER NULL, policy_spec TEXT, policy_hash TEXT,
         env_kwargs TEXT (JSON), seed INTEGER, episodes INTEGER (per task), tasks TEXT (JSON list),
         step_timeout_s REAL NULL,
         config_key TEXT (sha256 of all of the above but run_id/created: what resuming matches),
         provenance TEXT NULL (JSON: the machine and software that started the run; not matched))
    episodes(run_id → runs, task_id TEXT, task_version INTEGER (the id's vN), seed INTEGER,
             episode_index INTEGER, steps INTEGER, return REAL, wall_time_s REAL,
             terminated_reason TEXT, error TEXT NULL, metrics TEXT (JSON; NaN as null),
             fingerprint TEXT NULL, object_mesh TEXT NULL (the task's, from its built env),
             UNIQUE(run_id, task_id, seed))

Schema 2 added ``runs.provenance`` and ``episodes.fingerprint`` / ``object_mesh``; a schema-1 file
gains the columns (NULL in the old rows) when opened.

Every episode is its own committed transaction, so killing the evaluating process loses only the
episodes still running. Only one process writes (the evaluating parent; workers send it their
records). ``synchronous=NORMAL``: in WAL mode a committed episode survives the process being
killed; only an OS crash or power loss may drop the last ones.

`policy_hash` identifies what a spec ran: the sha256 of the file for ``file.py:attr``, of the
module's source for ``module:attr``, of the class name for the baselines and of the address for
``tcp://HOST:PORT``. Editing a policy file therefore starts a new run on ``--resume``.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import importlib.util
import json
import math
import sqlite3
from pathlib import Path
from typing import Any

from dexbench.errors import DexBenchError
from dexbench.evaluation.jsonio import to_jsonable

SCHEMA_VERSION = 2
SCHEMA = """
CREATE TABLE IF NOT EXISTS runs (
    run_id            INTEGER PRIMARY KEY AUTOINCREMENT,
    created           TEXT    NOT NULL,
    dexbench_version  TEXT    NOT NULL,
    suite_name        TEXT,
    suite_version     INTEGER,
    policy_spec       TEXT    NOT NULL,
    policy_hash       TEXT    NOT NULL,
    env_kwargs        TEXT    NOT NULL,
    seed              INTEGER NOT NULL,
    episodes          INTEGER NOT NULL,
    tasks             TEXT    NOT NULL,
    step_timeout_s    REAL,
    config_key        TEXT    NOT NULL,
    provenance        TEXT
);
CREATE INDEX IF NOT EXISTS runs_config ON runs(config_key);
CREATE TABLE IF NOT EXISTS episodes (
    run_id            INTEGER NOT NULL REFERENCES runs(run_id),
    task_id           TEXT    NOT NULL,
    task_version      INTEGER NOT NULL,
    seed              INTEGER NOT NULL,
    episode_index     INTEGER NOT NULL,
    steps             INTEGER NOT NULL,
    return            REAL,
    wall_time_s       REAL,
    terminated_reason TEXT,
    error             TEXT,
    metrics           TEXT    NOT NULL,
    fingerprint       TEXT,
    object_mesh       TEXT,
    UNIQUE (run_id, task_id, seed)
);
"""
#: The keys of a run config (`ResultsStore.start_run`); ``suite`` is ``{"name", "version"}`` or
#: None, ``step_timeout_s`` seconds or None (both optional).
CONFIG_KEYS = ("dexbench_version", "suite", "policy", "policy_hash", "env_kwargs", "seed",
               "episodes", "tasks", "step_timeout_s")
_OPTIONAL = ("suite", "step_timeout_s")
#: Columns added after schema 1: (table, column, type).
_ADDED_COLUMNS = (("runs", "provenance", "TEXT"), ("episodes", "fingerprint", "TEXT"),
                  ("episodes", "object_mesh", "TEXT"))


class StoreError(DexBenchError):
    """The results file is not a DexBench store, or a run/episode is inconsistent with it."""


# ---------------------------------------------------------------- policy hash
def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def policy_hash(spec: str) -> str:
    """``sha256:<hex>`` of what ``spec`` names (module docstring); the spec need not be loaded."""
    from dexbench.policies.baselines import BASELINES

    spec = spec.strip()
    if spec.startswith("tcp://"):
        return "sha256:" + _sha256(spec.encode())
    if spec in BASELINES:
        cls = BASELINES[spec]
        key = f"{cls.__module__}.{cls.__qualname__}".encode()
        if getattr(cls, "privileged", False):  # a planner's behaviour is its source
            key += Path(importlib.util.find_spec(cls.__module__).origin).read_bytes()
        return "sha256:" + _sha256(key)
    target = spec.rsplit(":", 1)[0] if ":" in spec else spec
    if target.endswith(".py") or "/" in target:
        path = Path(target).expanduser()
        try:
            return "sha256:" + _sha256(path.read_bytes())
        except OSError as exc:
            raise StoreError(f"policy spec {spec!r}: cannot read {path} to hash it ({exc}): check "
                             "the path") from exc
    try:
        mspec = importlib.util.find_spec(target)
    except (ImportError, ValueError):
        mspec = None
    origin = getattr(mspec, "origin", None)
    if origin and Path(origin).is_file():
        return "sha256:" + _sha256(Path(origin).read_bytes())
    return "sha256:" + _sha256(target.encode())  # no source (built-in or namespace module)


# ---------------------------------------------------------------- helpers
def _json(obj: Any) -> str:
    return json.dumps(to_jsonable(obj), sort_keys=True, separators=(",", ":"), allow_nan=False)


def _nan_if_none(value: Any) -> float:
    return math.nan if value is None else float(value)


def config_key(config: dict[str, Any]) -> str:
    """The sha256 of a run config's canonical JSON (what ``resume`` matches)."""
    missing = [k for k in CONFIG_KEYS if k not in config and k not in _OPTIONAL]
    if missing:
        raise StoreError(f"run config lacks {', '.join(missing)}: pass {', '.join(CONFIG_KEYS)}")
    canon = {k: config.get(k) for k in CONFIG_KEYS}
    canon["tasks"] = list(canon["tasks"])
    if canon["step_timeout_s"] is not None:
        canon["step_timeout_s"] = float(canon["step_timeout_s"])
    return _sha256(_json(canon).encode())


def task_version(task_id: str) -> int:
    """The ``vN`` of a task id."""
    from dexbench.task_id import parse_task_id

    return parse_task_id(task_id).version


def _first_line(exc: BaseException) -> str:
    return (str(exc).splitlines() or [type(exc).__name__])[0]


def _utc_now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


# ---------------------------------------------------------------- store
class ResultsStore:
    """A SQLite results file (created on first use). Usable as a context manager."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._lock: Any = None
        try:
            self._open()
        except sqlite3.Error as exc:
            raise StoreError(f"{self.path}: {_first_line(exc)} (a damaged or foreign SQLite "
                             "file: pass a new --store path)") from None

    def _lock_for_writing(self) -> None:
        """One writer per store: a second run fails at once with one line instead of racing the
        first for the same (task, seed) rows (an advisory lock on ``<store>.lock``)."""
        if self._lock is not None:
            return
        try:
            import fcntl
        except ImportError:  # pragma: no cover - not POSIX: SQLite's own locking only
            return
        handle = open(self.path.with_name(self.path.name + ".lock"), "a+")  # noqa: SIM115
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            handle.close()
            raise StoreError(f"{self.path} is being written by another dexbench run: wait for it "
                             "to finish or pass another --store") from None
        self._lock = handle

    def _open(self) -> None:
        if self.path.exists() and self.path.stat().st_size and not is_store(self.path):
            raise StoreError(f"{self.path} exists and is not a SQLite file: pass a new path or "
                             "an existing results store")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._db = sqlite3.connect(str(self.path), timeout=30.0, isolation_level=None)
        self._db.row_factory = sqlite3.Row
        mode = self._db.execute("PRAGMA journal_mode=WAL").fetchone()[0]
        if str(mode).lower() != "wal":
            raise StoreError(f"{self.path}: SQLite refused WAL mode (got {mode!r}): put the store "
                             "on a local filesystem")
        self._db.execute("PRAGMA synchronous=NORMAL")
        self._db.execute("PRAGMA foreign_keys=ON")
        version = self._db.execute("PRAGMA user_version").fetchone()[0]
        if version > SCHEMA_VERSION:
            raise StoreError(f"{self.path} has store schema {version}, newer than this "
                             f"dexbench's {SCHEMA_VERSION}: upgrade dexbench")
        self._db.executescript(SCHEMA)  # idempotent (IF NOT EXISTS)
        self._add_missing_columns()
        if version < SCHEMA_VERSION:
            self._db.execute(f"PRAGMA user_version={SCHEMA_VERSION}")

    def _add_missing_columns(self) -> None:
        """Upgrade an older file in place (`_ADDED_COLUMNS`; old rows read NULL)."""
        for table, column, kind in _ADDED_COLUMNS:
            have = {r["name"] for r in self._db.execute(f"PRAGMA table_info({table})")}
            if column not in have:
                try:
                    self._db.execute(f"ALTER TABLE {table} ADD COLUMN {column} {kind}")
                except sqlite3.OperationalError as exc:  # another process added it meanwhile
                    if "duplicate column" not in str(exc):
                        raise

    # -- lifecycle
    def close(self) -> None:
        """Checkpoint the write-ahead log into the main file (a copy of the ``.sqlite`` file
        alone then holds every episode), release the writer lock and close."""
        try:
            self._db.execute("PRAGMA wal_checkpoint(TRUNCATE)")
        except sqlite3.Error:
            pass  # another connection is reading: its close checkpoints later
        finally:
            self._db.close()
            if self._lock is not None:
                self._lock.close()
                self._lock = None

    def __enter__(self) -> ResultsStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def journal_mode(self) -> str:
        return str(self._db.execute("PRAGMA journal_mode").fetchone()[0]).lower()

    # -- runs
    def find_run(self, config: dict[str, Any]) -> int | None:
        """The latest run with exactly this config, or None."""
        row = self._db.execute("SELECT run_id FROM runs WHERE config_key = ? ORDER BY run_id DESC "
                               "LIMIT 1", (config_key(config),)).fetchone()
        return None if row is None else int(row["run_id"])

    def start_run(self, config: dict[str, Any], resume: bool = False) -> int:
        """A new run for ``config`` (keys `CONFIG_KEYS`); with ``resume``, the latest run with the
        same config when there is one."""
        self._lock_for_writing()
        key = config_key(config)
        if resume:
            found = self.find_run(config)
            if found is not None:
                return found
        suite = config.get("suite") or {}
        cur = self._db.execute(
            "INSERT INTO runs (created, dexbench_version, suite_name, suite_version, policy_spec, "
            "policy_hash, env_kwargs, seed, episodes, tasks, step_timeout_s, config_key, provenance) "
            "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
            (_utc_now(), str(config["dexbench_version"]), suite.get("name"), suite.get("version"),
             str(config["policy"]), str(config["policy_hash"]), _json(config["env_kwargs"]),
             int(config["seed"]), int(config["episodes"]), _json(list(config["tasks"])),
             None if config.get("step_timeout_s") is None else float(config["step_timeout_s"]),
             key, None if config.get("provenance") is None else _json(config["provenance"])))
        return int(cur.lastrowid)

    def runs(self) -> list[dict[str, Any]]:
        """Every run (oldest first) with its config and ``n_episodes`` stored so far."""
        rows = self._db.execute(
            "SELECT r.*, (SELECT COUNT(*) FROM episodes e WHERE e.run_id = r.run_id) AS n_episodes "
            "FROM runs r ORDER BY r.run_id").fetchall()
        return [self._run_dict(r) for r in rows]

    def run(self, run_id: int) -> dict[str, Any]:
        """One run (as in `runs`); `StoreError` when absent."""
        for r in self.runs():
            if r["run_id"] == int(run_id):
                return r
        ids = [r["run_id"] for r in self.runs()]
        raise StoreError(f"{self.path} has no run {run_id}: runs there are "
                         f"{', '.join(map(str, ids)) or '(none)'}")

    def latest_run(self) -> int | None:
        row = self._db.execute("SELECT MAX(run_id) AS m FROM runs").fetchone()
        return None if row["m"] is None else int(row["m"])

    @staticmethod
    def _run_dict(row: sqlite3.Row) -> dict[str, Any]:
        suite = None
        if row["suite_name"] is not None:
            suite = {"name": row["suite_name"], "version": row["suite_version"]}
        return {"run_id": int(row["run_id"]), "created": row["created"],
                "dexbench_version": row["dexbench_version"], "suite": suite,
                "policy": row["policy_spec"], "policy_hash": row["policy_hash"],
                "env_kwargs": json.loads(row["env_kwargs"]), "seed": int(row["seed"]),
                "episodes": int(row["episodes"]), "tasks": json.loads(row["tasks"]),
                "step_timeout_s": row["step_timeout_s"], "n_episodes": int(row["n_episodes"]),
                "provenance": None if row["provenance"] is None else json.loads(row["provenance"])}

    # -- episodes
    def add_episode(self, run_id: int, record: dict[str, Any], episode_index: int | None = None) -> None:
        """Store and commit one episode record (as `run_episode` returns it). ``episode_index``
        defaults to ``seed - run seed``. A second record for the same (task, seed) of a run raises
        `sqlite3.IntegrityError`."""
        if episode_index is None:
            row = self._db.execute("SELECT seed FROM runs WHERE run_id = ?", (run_id,)).fetchone()
            if row is None:
                raise StoreError(f"{self.path} has no run {run_id}: start_run first")
            episode_index = int(record["seed"]) - int(row["seed"])
        ret = float(record["return"])
        wall = record.get("wall_time_s")
        self._db.execute(
            "INSERT INTO episodes (run_id, task_id, task_version, seed, episode_index, steps, "
            "return, wall_time_s, terminated_reason, error, metrics, fingerprint, object_mesh) "
            "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
            (int(run_id), str(record["task_id"]), task_version(record["task_id"]),
             int(record["seed"]), int(episode_index), int(record["steps"]),
             ret if math.isfinite(ret) else None,
             None if wall is None else float(wall), record.get("terminated_reason"),
             record.get("error"), _json(record.get("metrics", {})), record.get("fingerprint"),
             record.get("object_mesh")))
        # Copy the committed episode into the main file now (cheap: a few pages), so that even
        # after a SIGKILL a copy of the ``.sqlite`` file alone holds every stored episode.
        self._db.execute("PRAGMA wal_checkpoint(PASSIVE)")

    def done(self, run_id: int) -> set[tuple[str, int]]:
        """The (task id, seed) pairs of ``run_id`` already stored."""
        rows = self._db.execute("SELECT task_id, seed FROM episodes WHERE run_id = ?", (run_id,))
        return {(r["task_id"], int(r["seed"])) for r in rows}

    def episodes(self, run_id: int) -> list[dict[str, Any]]:
        """The stored records of ``run_id`` in the run's canonical (task list, seed) order, shaped
        like `run_episode`'s (metrics stored as null read back as NaN)."""
        order = {}
        row = self._db.execute("SELECT tasks FROM runs WHERE run_id = ?", (run_id,)).fetchone()
        if row is not None:
            order = {t: i for i, t in enumerate(json.loads(row["tasks"]))}
        rows = self._db.execute("SELECT * FROM episodes WHERE run_id = ?", (run_id,)).fetchall()
        out = [{
            "task_id": r["task_id"],
            "seed": int(r["seed"]),
            "steps": int(r["steps"]),
            "return": _nan_if_none(r["return"]),
            "wall_time_s": _nan_if_none(r["wall_time_s"]),
            "terminated_reason": r["terminated_reason"],
            "metrics": {k: (math.nan if v is None else v)
                        for k, v in json.loads(r["metrics"]).items()},
            "error": r["error"],
            "fingerprint": r["fingerprint"],
            "object_mesh": r["object_mesh"],
        } for r in rows]
        out.sort(key=lambda e: (order.get(e["task_id"], len(order)), e["task_id"], e["seed"]))
        return out


def is_store(path: str | Path) -> bool:
    """Whether ``path`` is a SQLite file (by its 16-byte header)."""
    try:
        with open(path, "rb") as fh:
            return fh.read(16) == b"SQLite format 3\x00"
    except OSError:
        return False
