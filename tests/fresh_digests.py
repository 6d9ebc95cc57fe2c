"""Digests of seeded episodes and starts computed in two fresh interpreters at once.

The reproducibility tests (``test_env``, ``test_starts``) compare what two processes give for
the same seed, and what one gives for two seeds. Both interpreters compute every case in one run,
side by side, so the suite spawns two interpreters instead of one per case and seed.
"""

from __future__ import annotations

import functools
import json
import subprocess
import sys

TASK = "DexBench/Relocate-mustard-v2"
#: (seed, start mode) of the whole-episode rollouts and of the start states
ROLLOUTS = ((3, "object"), (4, "object"), (3, "task"), (4, "task"))
STARTS = ((11, "object"), (12, "object"), (11, "task+object"), (12, "task+object"))

_CODE = f"""
import hashlib, json
import gymnasium as gym, numpy as np

def rollout(seed, start):
    # Whole episode from a seeded start with seeded random actions, never stepped past its end
    # (random actions knock the object off track after the pre-grasp phase): the end is part of
    # what must be reproducible.
    e = gym.make({TASK!r}, start=start)
    o, _ = e.reset(seed=seed)
    h = hashlib.sha256(o.tobytes())
    rng = np.random.default_rng(0)
    for k in range(1, e.unwrapped.horizon + 1):
        o, r, term, trunc, info = e.step(rng.uniform(-1, 1, e.action_space.shape).astype(np.float32))
        h.update(o.tobytes()); h.update(np.float64(r).tobytes())
        if term or trunc:
            break
    return [h.hexdigest(), k, info["terminated_reason"]]

def start_state(seed, start):
    e = gym.make({TASK!r}, start=start).unwrapped
    o, _ = e.reset(seed=seed)
    return hashlib.sha256(o.tobytes() + e.data.qpos.tobytes() + e.reference_actions.tobytes()).hexdigest()

print(json.dumps({{
    "rollouts": {{f"{{s}}/{{m}}": rollout(s, m) for s, m in {ROLLOUTS!r}}},
    "starts": {{f"{{s}}/{{m}}": start_state(s, m) for s, m in {STARTS!r}}},
}}))
"""


@functools.lru_cache(maxsize=1)
def two_processes() -> tuple[dict, dict]:
    """What two fresh interpreters, run at the same time, give for every case."""
    procs = [subprocess.Popen([sys.executable, "-c", _CODE], stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for _ in range(2)]
    out = []
    for p in procs:
        stdout, stderr = p.communicate(timeout=300)
        assert p.returncode == 0, stderr
        out.append(json.loads(stdout.strip().splitlines()[-1]))
    return out[0], out[1]


def rollout(process: int, seed: int, start: str) -> tuple[str, int, str]:
    """(digest of every observation and reward, steps, end reason) in fresh process 0 or 1."""
    digest, steps, reason = two_processes()[process]["rollouts"][f"{seed}/{start}"]
    return digest, int(steps), reason


def start_digest(process: int, seed: int, start: str) -> str:
    """Digest of the observation, qpos and reference actions right after a seeded reset."""
    return two_processes()[process]["starts"][f"{seed}/{start}"]
