"""The process-sharded vector env: ``num_envs`` envs split over worker processes.

Each worker runs one in-process `DexVectorEnv` over its shard of the envs (its physics in the
worker's own thread), so the shards' Python and physics run on separate cores with no GIL
between them. Env i keeps its seed (``seed + i``) and its actions, and a worker's batch is the
single env bit for bit, so env i of a sharded batch is env i of an in-process batch, observations,
rewards and ``info`` included (``tests/test_vector.py``). One message per worker per call: the
parent sends the shard's rows of the actions and concatenates the shards' batched results.

Messages go over `multiprocessing` pipes between DexBench's own processes (as the evaluation's
process pool does); nothing is read from outside. Workers start with ``forkserver`` where the
platform has it, else ``spawn`` (as Stable-Baselines3's ``SubprocVecEnv``: ``fork`` is unsafe in a
process with threads), with DexBench preloaded in the fork server. Either way a script that makes
the vector env must guard its entry point with ``if __name__ == "__main__":``, or pass
``workers=1``.
"""

from __future__ import annotations

import multiprocessing as mp
from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from dexbench.tasks.vector import DexVectorEnv, check_actions

#: Seconds the parent waits for a worker to build its envs.
START_TIMEOUT_S = 300.0


class ShardedVectorEnv(VectorEnv):
    """``num_envs`` envs of ``task_id`` over ``workers`` processes (shards as even as they go,
    env order kept), each stepping its shard on ``threads`` physics threads. The other keywords
    are `DexEnv`'s. Seeds, autoreset (``NextStep``), the batched ``info`` and ``reset_mask`` are
    `DexVectorEnv`'s."""

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(self, task_id: str, num_envs: int, workers: int, threads: int = 1,
                 **kwargs: Any) -> None:
        if not isinstance(num_envs, int) or isinstance(num_envs, bool) or num_envs < 1:
            raise ValueError(f"num_envs={num_envs!r}: pass a whole number ≥ 1")
        workers = max(1, min(int(workers), num_envs))
        self.task_id, self.num_envs = task_id, num_envs
        bounds = np.linspace(0, num_envs, workers + 1).round().astype(int)
        self.shards = [slice(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:], strict=True)]
        ctx = _context()
        self._conns, self._procs = [], []
        self._closed_workers = False
        for w, shard in enumerate(self.shards):
            parent, child = ctx.Pipe()
            p = ctx.Process(target=_worker_main, name=f"dexbench-vector-{w}", daemon=True,
                            args=(child, task_id, shard.stop - shard.start, threads, kwargs))
            p.start()
            child.close()
            self._conns.append(parent)
            self._procs.append(p)
        try:
            spaces = [self._receive(w, START_TIMEOUT_S) for w in range(len(self.shards))]
        except BaseException:
            self.close_extras()  # the other workers too: nothing is left running
            raise
        self.single_observation_space, self.single_action_space = spaces[0]
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)

    # ------------------------------------------------------------------ gym API
    def reset(self, *, seed: int | list[int | None] | None = None, options: dict | None = None):
        """As `DexVectorEnv.reset`: an int seeds env i with ``seed + i``; a list, one per env."""
        seeds = _seeds(seed, self.num_envs)
        options = dict(options or {})
        mask = np.asarray(options.pop("reset_mask", np.ones(self.num_envs, dtype=bool)), dtype=bool)
        if mask.shape != (self.num_envs,):
            raise ValueError(f"reset_mask has shape {mask.shape}, expected ({self.num_envs},)")
        for w, s in enumerate(self.shards):
            self._send(w, "reset", (seeds[s], {**options, "reset_mask": mask[s]}))
        parts = [self._receive(w) for w in range(len(self.shards))]
        obs = np.concatenate([p[0] for p in parts])
        return obs, merge_infos([p[1] for p in parts], self._sizes())

    def step(self, actions):
        actions = np.asarray(actions)
        if actions.shape[:1] != (self.num_envs,):
            raise ValueError(f"actions have shape {actions.shape}, expected "
                             f"{self.action_space.shape}: one row per env")
        # The first bad row raises the single env's error, before any physics.
        check_actions(actions, self.single_action_space.shape, self.task_id)
        for w, s in enumerate(self.shards):
            self._send(w, "step", actions[s])
        parts = [self._receive(w) for w in range(len(self.shards))]
        obs, rew, term, trunc = (np.concatenate([p[i] for p in parts]) for i in range(4))
        return obs, rew, term, trunc, merge_infos([p[4] for p in parts], self._sizes())

    def close_extras(self, **kwargs: Any) -> None:
        if self._closed_workers:
            return
        self._closed_workers = True
        for conn in self._conns:
            try:
                conn.send(("close", None))
            except (BrokenPipeError, OSError):
                pass
        for p in self._procs:
            p.join(timeout=10)
            if p.is_alive():
                p.terminate()
                p.join(timeout=5)
        for conn in self._conns:
            conn.close()

    # ------------------------------------------------------------------ helpers
    def _sizes(self) -> list[int]:
        return [s.stop - s.start for s in self.shards]

    def _send(self, w: int, cmd: str, arg: Any) -> None:
        try:
            self._conns[w].send((cmd, arg))
        except (BrokenPipeError, ConnectionResetError):
            raise self._died(w) from None

    def _died(self, w: int) -> RuntimeError:
        self._procs[w].join(timeout=1)
        return RuntimeError(
            f"{self.task_id}: vector env worker {w} died (exit code {self._procs[w].exitcode}): "
            "rerun with workers=1 to see the error in this process (a script must make the "
            'vector env under `if __name__ == "__main__":`)')

    def _receive(self, w: int, timeout: float | None = None) -> Any:
        """Worker ``w``'s answer; its exception re-raised here; a dead worker named."""
        conn = self._conns[w]
        try:
            if timeout is not None and not conn.poll(timeout):
                raise RuntimeError(f"{self.task_id}: vector env worker {w} did not answer in "
                                   f"{timeout:.0f} s; its envs may not build here")
            kind, payload = conn.recv()
        except (EOFError, ConnectionResetError):
            raise self._died(w) from None
        if kind == "error":
            raise payload
        return payload


def _context():
    """``forkserver`` (DexBench preloaded in the server, so a worker starts in milliseconds)
    where the platform has it, else ``spawn``."""
    if "forkserver" not in mp.get_all_start_methods():
        return mp.get_context("spawn")
    ctx = mp.get_context("forkserver")
    ctx.set_forkserver_preload(["dexbench.tasks.sharded"])
    return ctx


def _seeds(seed: int | list[int | None] | None, n: int) -> np.ndarray:
    """One seed (or None) per env: an int gives env i ``seed + i``."""
    if seed is None:
        return np.full(n, None, dtype=object)
    if isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
        return np.array([int(seed) + i for i in range(n)], dtype=object)
    seeds = list(seed)
    if len(seeds) != n:
        raise ValueError(f"{len(seeds)} seeds for {n} envs: pass one per env, an int (env i "
                         "gets seed + i) or None")
    return np.array(seeds, dtype=object)


def merge_infos(parts: list[dict[str, Any]], sizes: list[int]) -> dict[str, Any]:
    """Concatenate batched infos (Gymnasium's layout: ``key`` and its ``_key`` mask) of
    consecutive shards of ``sizes`` envs into the info of one batch, exactly as Gymnasium's
    env-by-env ``_add_info`` would build it (a key's dtype is its first env's)."""
    n = sum(sizes)
    keys: list[str] = []
    for part in parts:
        keys += [k for k in part if not _is_mask(k, part) and k not in keys]
    out: dict[str, Any] = {}
    offsets = np.cumsum([0, *sizes])
    for key in keys:
        present = [(i, p) for i, p in enumerate(parts) if key in p]
        first = present[0][1][key]
        if isinstance(first, dict):
            value = merge_infos([p.get(key, {}) for p in parts], sizes)
        else:
            value = np.zeros((n, *first.shape[1:]), dtype=first.dtype)
            if first.dtype == object:
                value[:] = None
            for i, p in present:
                value[offsets[i]:offsets[i + 1]] = p[key]
        mask = np.zeros(n, dtype=np.bool_)
        for i, p in present:
            mask[offsets[i]:offsets[i + 1]] = p[f"_{key}"]
        out[key], out[f"_{key}"] = value, mask
    return out


def _is_mask(key: str, info: dict) -> bool:
    return key.startswith("_") and key[1:] in info


def _worker_main(conn, task_id: str, n: int, threads: int, kwargs: dict[str, Any]) -> None:
    """A worker: one in-process `DexVectorEnv` of ``n`` envs, answering the parent's calls."""
    try:
        venv = DexVectorEnv(task_id, n, threads=threads, **kwargs)
        conn.send(("ok", (venv.single_observation_space, venv.single_action_space)))
    except Exception as exc:  # the parent re-raises it
        _send_error(conn, exc)
        return
    try:
        while True:
            cmd, arg = conn.recv()
            if cmd == "close":
                break
            try:
                if cmd == "step":
                    out = venv.step(arg)
                else:
                    seeds, options = arg
                    out = venv.reset(seed=list(seeds), options=options)
                conn.send(("ok", out))
            except Exception as exc:
                _send_error(conn, exc)
    except (EOFError, OSError, KeyboardInterrupt):  # the parent closed or died
        pass
    finally:
        venv.close()
        conn.close()


def _send_error(conn, exc: Exception) -> None:
    try:
        conn.send(("error", exc))
    except Exception:  # an exception that does not pickle: its text
        conn.send(("error", RuntimeError(f"{type(exc).__name__}: {exc}")))
