"""The ``dexbench`` command: ``list``, ``info``, ``evaluate``, ``report``, ``certify``,
``ablate``, ``leaderboard build``, ``data import`` and ``data export`` (``dexbench COMMAND --help``
for each).

Imports are lazy so that ``dexbench list`` does not load MuJoCo.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from dexbench.task_id import KNOWN_HANDS

EVALUATE_EPILOG = """\
exit status:
  0    every episode ran without error (successful or not)
  3    some episodes failed (build error, policy error or timeout, action error, worker
       crash or hang, physics error); the JSON and the store are still written and the
       count is printed to stderr
  2    usage error (bad arguments, unknown task ids, bad policy or reward spec)
  130  interrupted (Ctrl-C)
  143  terminated (SIGTERM); like Ctrl-C, the episodes finished so far are in the store
"""
#: `dexbench evaluate`'s exit status when some episodes failed (EVALUATE_EPILOG).
EXIT_FAILED_EPISODES = 3


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="dexbench", description="DexBench: dexterous-hand benchmark")
    sub = p.add_subparsers(dest="command", required=True,
                           metavar="{list,info,evaluate,report,certify,ablate,leaderboard,data,video}")
    for add in (_add_list, _add_info, _add_data, _add_ablate, _add_evaluate, _add_certify,
                _add_report, _add_leaderboard, _add_video):
        add(sub)
    return p


def _add_list(sub: Any) -> None:
    """``dexbench list``: task ids, filtered."""
    from dexbench.references.library import SOURCE_MESH  # the reference sources

    ls = sub.add_parser("list", help="print task ids, one per line")
    ls.add_argument("--family", help="e.g. Relocate")
    ls.add_argument("--object", help="object short name, e.g. mustard")
    ls.add_argument("--source", help=f"one of {', '.join(SOURCE_MESH)}")
    ls.add_argument("--hand", help=f"one of {', '.join(KNOWN_HANDS)}")
    ls.add_argument("--menagerie", choices=("yes", "no"), default=None,
                    help="only ids that need a MuJoCo Menagerie model (yes) or that build with pip "
                    "packages alone (no)")
    ls.add_argument("--mark", action="store_true",
                    help="append '  [menagerie]' to ids that need a Menagerie model")
    ls.add_argument("--count", action="store_true", help="print only the number of ids")


def _add_info(sub: Any) -> None:
    """``dexbench info ID``: a task card."""
    info = sub.add_parser("info", help="print a task card (builds the env)")
    info.add_argument("task_id", metavar="ID")


def _add_data(sub: Any) -> None:
    """``dexbench data import``: datasets into references; ``data export``: rollouts into a
    dataset."""
    data = sub.add_parser("data", help="dataset tools")
    data_sub = data.add_subparsers(dest="data_command", required=True)
    imp = data_sub.add_parser("import", help="convert a dataset into DexBench references")
    imp.add_argument("format", choices=("dexycb", "tcdm", "vividex"),
                     help="dexycb: raw DexYCB layout; tcdm: TCDM/GRAB; vividex: DexYCB-derived Adroit")
    imp.add_argument("path", type=Path, help="the dataset folder")
    imp.add_argument("--out", type=Path, default=None,
                     help="output folder (default <cache>/imported/<format>, registered as tasks)")
    exp = data_sub.add_parser("export", help="write a policy's rollouts as a dataset (docs/DATASETS.md)")
    exp.add_argument("--format", required=True, choices=("minari",),
                     help="minari: a Minari dataset (needs the `data` extra)")
    exp.add_argument("--task", required=True, metavar="ID", help="task id")
    exp.add_argument("--policy", required=True, metavar="SPEC",
                     help="as for evaluate: replay, oracle, reference, package.module:attr, ...")
    exp.add_argument("--episodes", type=_positive_int, default=10, metavar="N",
                     help="episodes (default 10)")
    exp.add_argument("--seed", type=_seed, default=0, metavar="S",
                     help="episode i uses seed S + i (default 0)")
    exp.add_argument("--dataset-id", metavar="ID", default=None,
                     help="the dataset id (default dexbench/<family>-<object>/<policy>-v0)")
    exp.add_argument("--root", type=Path, default=None, metavar="DIR",
                     help="the Minari datasets folder (default MINARI_DATASETS_PATH, else "
                          "~/.minari/datasets)")
    exp.add_argument("--overwrite", action="store_true", help="replace an existing dataset")
    exp.add_argument("--author", default="DexBench", help="the dataset's author (default DexBench)")
    exp.add_argument("--code-permalink", metavar="URL", default=None,
                     help="link to the code (default: the dexbench version and git commit)")


def _add_ablate(sub: Any) -> None:
    """``dexbench ablate``: PPO per (task, reward, seed)."""
    ab = sub.add_parser("ablate", help="train PPO per (task, reward, seed); score by task success")
    abt = ab.add_mutually_exclusive_group(required=True)
    abt.add_argument("--tasks", nargs="+", metavar="ID", help="task ids")
    abt.add_argument("--suite", metavar="NAME", help="a suite (see evaluate --suite)")
    ab.add_argument("--rewards", nargs="+", required=True, metavar="SPEC",
                    help='reward specs, e.g. "position" "position+wrench_support"')
    ab.add_argument("--steps", type=_positive_int, default=20000, help="env steps per run")
    ab.add_argument("--seeds", type=_positive_int, default=3,
                    help="training seeds per (task, reward) (default 3)")
    ab.add_argument("--eval-seeds", type=_positive_int, default=20,
                    help="held-out evaluation start seeds per run (default 20)")
    ab.add_argument("--curve-seeds", type=_positive_int, default=5,
                    help="evaluation seeds per learning-curve point (default 5)")
    ab.add_argument("--eval-every", type=_positive_int, default=None,
                    help="steps between learning-curve evaluations (default steps/5)")
    ab.add_argument("--num-envs", type=_positive_int, default=2,
                    help="envs of the native vector env PPO trains on (default 2)")
    ab.add_argument("--log-std-init", type=float, default=-1.5,
                    help="the policy's initial log std (normalised actions; default -1.5)")
    ab.add_argument("--action-mode", choices=("absolute", "residual"), default="residual")
    ab.add_argument("--normalize", action="store_true",
                    help="train on running-normalised observations and rewards (SB3 VecNormalize)")
    ab.add_argument("--out", type=Path, default=Path("results/ablation"))


def _add_evaluate(sub: Any) -> None:
    """``dexbench evaluate``: a policy on tasks (`dexbench.evaluation.runner.evaluate`)."""
    ev = sub.add_parser("evaluate", help="run a policy on tasks and write a JSON report",
                        epilog=EVALUATE_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    which = ev.add_mutually_exclusive_group(required=True)
    which.add_argument("--task", action="append", metavar="ID", help="task id (repeatable)")
    which.add_argument("--suite", metavar="NAME",
                       help="a suite manifest (dexbench/suites/*.json): default, dexycb-relocate-5, "
                            "dexycb-relocate, tcdm, cross-hand")
    ev.add_argument("--split", metavar="S", default=None,
                    help="a split of the suite (e.g. seen_subjects, unseen_objects)")
    ev.add_argument("--policy", required=True, metavar="SPEC",
                    help="zero, random, replay, follow (replay adapted to the object's start, "
                         "privileged), hold (the start pose), reference (teleports objects), "
                         "oracle (privileged MPPI), package.module:attr or file.py:attr")
    ev.add_argument("--episodes", type=_positive_int, default=None, metavar="N",
                    help="episodes per task (default: the suite's, else 1)")
    ev.add_argument("--seed", type=_seed, default=None, metavar="S",
                    help="episode i uses seed S + i (default: the suite's, else 0)")
    ev.add_argument("--json", metavar="OUT", help="write the full report here")
    ev.add_argument("--reward", metavar="R", help="reward spec (default: the family's)")
    ev.add_argument("--action-mode", choices=("absolute", "residual"), default=None,
                    help="absolute (default) or residual")
    ev.add_argument("--obs-mode", choices=("state", "state_dict", "pointcloud", "rgbd"), default=None,
                    help="what the policy observes (default state; docs/OBSERVATIONS.md)")
    ev.add_argument("--quiet", action="store_true", help="no per-episode progress lines")
    ev.add_argument("--workers", type=_positive_int, default=1, metavar="N",
                    help="run episodes in N processes (same results as 1)")
    ev.add_argument("--batch", type=_positive_int, default=1, metavar="B",
                    help="with one worker: B episodes of a task in lockstep, their physics on a "
                         "thread pool (same results as 1)")
    ev.add_argument("--physics", default=None, metavar="P",
                    help="physics profile: shipped (default), fast, fast_elliptic (docs/PHYSICS.md)")
    ev.add_argument("--store", type=Path, default=None, metavar="DB",
                    help="SQLite results file: every episode is committed as it finishes")
    ev.add_argument("--resume", action="store_true",
                    help="continue the latest run in --store with the same config, skipping the "
                         "episodes already there")
    ev.add_argument("--step-timeout", type=_positive_float, default=None, metavar="S",
                    help="a policy step slower than S seconds fails the episode (policy_timeout)")
    ev.add_argument("--episode-timeout", type=_positive_float, default=None, metavar="S",
                    help="a worker silent for S seconds during an episode is killed and the episode "
                         "failed (worker_hung); default: --step-timeout x horizon + a margin")
    ev.add_argument("--backend", choices=("local", "ray"), default="local",
                    help="local processes (default) or Ray actors (needs the `distributed` extra)")
    ev.add_argument("--ray-address", metavar="ADDR", default=None,
                    help="with --backend ray: the cluster to join (default RAY_ADDRESS, else a local "
                         "instance with --workers CPUs)")


def _add_certify(sub: Any) -> None:
    """``dexbench certify``: the privileged oracle on tasks."""
    cert = sub.add_parser("certify", help="run the privileged oracle; certify solvable tasks")
    certw = cert.add_mutually_exclusive_group(required=True)
    certw.add_argument("--suite", metavar="NAME", help="every task of a suite")
    certw.add_argument("--tasks", nargs="+", metavar="ID", help="task ids")
    certw.add_argument("--oracle-split", choices=("tuning", "held_out"), default=None,
                       help="every DexYCB-derived Relocate task on Adroit of the oracle's tuning "
                            "(subjects 01-03) or held-out (04-08) split (docs/CERTIFY.md)")
    cert.add_argument("--split", metavar="S", default=None, help="a split of the suite")
    cert.add_argument("--nominal", action="store_true",
                      help="from the reference's nominal start (default: the suite's seed-0 start)")
    cert.add_argument("--budget", type=float, default=None, metavar="S",
                      help="no new attempt after S seconds of a task's start seed (default 180)")
    cert.add_argument("--start-seeds", type=_positive_int, default=1, metavar="K",
                      help="start seeds 0..K-1, each with its own attempts; a task is witnessed "
                           "on at least 2 of 3 (default 1: seed 0)")
    cert.add_argument("--attempts", type=_positive_int, default=3,
                      help="oracle runs (seeds) per task until one succeeds (default 3)")
    cert.add_argument("--workers", type=_positive_int, default=1, metavar="N",
                      help="tasks in N processes (each oracle uses every core; default 1)")
    cert.add_argument("--out", type=Path, default=None,
                      help="run folder (default <cache>/certify/<suite or 'tasks'>)")
    cert.add_argument("--retry-failed", action="store_true",
                      help="when resuming, run the tasks that were not certified again")
    cert.add_argument("--fresh", action="store_true",
                      help="start over instead of resuming the run folder's log")
    cert.add_argument("--publish", metavar="FILE", type=Path, default=None,
                      help="also write the derived numbers here, e.g. "
                           "dexbench/certificates/<suite>.json (committed; read by `dexbench info`)")
    cert.add_argument("--json", metavar="OUT", type=Path, default=None,
                      help="also write the first attempts as the report `dexbench evaluate --policy "
                           "oracle --json OUT` gives (same episodes; a leaderboard submission)")
    cert.add_argument("--samples", type=_positive_int, default=None, help="oracle rollouts per step")
    cert.add_argument("--horizon", type=_positive_int, default=None,
                      help="oracle planning horizon (control steps)")


def _add_report(sub: Any) -> None:
    """``dexbench report``: the summary of a results file."""
    rep = sub.add_parser("report", help="print the Markdown summary of a results file")
    rep.add_argument("results", type=Path, metavar="RESULTS",
                     help="a JSON report (evaluate --json) or a SQLite store (evaluate --store)")
    rep.add_argument("--run", type=int, default=None, metavar="ID",
                     help="the store's run to report (default: the latest)")
    rep.add_argument("--runs", action="store_true", help="list the store's runs instead")


def _add_leaderboard(sub: Any) -> None:
    """``dexbench leaderboard build``."""
    lb = sub.add_parser("leaderboard", help="validate leaderboard submissions and render the page")
    lb_sub = lb.add_subparsers(dest="leaderboard_command", required=True)
    lbb = lb_sub.add_parser("build", help="validate submissions/, write README.md, index.html, plots/")
    lbb.add_argument("--root", type=Path, default=Path("leaderboard"),
                     help="the leaderboard folder (default: ./leaderboard)")
    lbb.add_argument("--check", action="store_true",
                     help="write nothing; fail if a submission is rejected or the page is out of date")

def _int_at_least(minimum: int, why: str):
    """An argparse type: an integer >= ``minimum`` (``why`` says what the bound is for)."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"{value} < {minimum}: {why}")
        return value

    return parse


_positive_int = _int_at_least(1, "run at least one episode")
_seed = _int_at_least(0, "seeds are integers >= 0")


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not value > 0 or not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"{text}: give a positive number of seconds")
    return value


def _cmd_list(args: argparse.Namespace) -> int:
    from dexbench.registry import list_tasks, needs_menagerie

    tasks = list_tasks(args.family, args.object, args.source, args.hand)
    if args.menagerie is not None:
        tasks = [e for e in tasks if needs_menagerie(e) == (args.menagerie == "yes")]
    if args.count:
        print(len(tasks))
    else:
        for entry in tasks:
            print(entry.id + ("  [menagerie]" if args.mark and needs_menagerie(entry) else ""))
    return 0


def _cmd_info(args: argparse.Namespace) -> int:
    from dexbench.registry import iter_tasks
    from dexbench.task_id import parse_task_id
    from dexbench.tasks.factory import make_env

    tid = parse_task_id(args.task_id)
    source = next((e.source for e in iter_tasks() if e.task == tid), "unregistered")
    env = make_env(str(tid))
    try:
        rows = [
            ("id", str(tid)),
            ("family", tid.family),
            ("goal", env.family.goal_text),
            ("object", tid.object),
            ("reference", tid.reference),
            ("source", source),
            ("hand", f"{tid.hand} ({env.hand.side}; {env.hand.source})"),
            ("fingertips", ", ".join(env.hand.fingers)),
            ("horizon", f"{env.horizon} steps ({env.horizon * env.control_dt:.2f} s at "
                        f"{round(1 / env.control_dt)} Hz)"),
            ("pre-grasp steps", str(env.reference.pregrasp_step)),
            ("action size", f"{env.action_space.shape[0]} (normalised to [-1, 1])"),
            ("observation size", str(env.observation_space.shape[0])),
            ("success", env.family.success_text),
            ("default reward", env.family.default_reward),
            ("object mesh", env.object_mesh),
            ("fingerprint", env.fingerprint),
            ("certified", _certificate_text(str(tid), env.fingerprint)),
            ("fragility", _fragility_text(str(tid), env.fingerprint)),
            ("start", _starts_text(env.start)),
            *_start_rows(env, str(tid)),
        ]
    finally:
        env.close()
    width = max(len(k) for k, _ in rows)
    for key, value in rows:
        print(f"{key:<{width}}  {value}")
    return 0


def _starts_text(start: str) -> str:
    from dexbench.tasks.starts import describe

    return describe(start)


def _start_rows(env: Any, task_id: str) -> list[tuple[str, str]]:
    """Card rows on the reference's cut (Relocate), its settled start (DexYCB-derived) and whether
    the suites leave it out (`dexbench.suites.reference_flags`)."""
    from dexbench.suites import reference_flags
    from dexbench.tasks import starts

    rows = []
    if env.family.name == "Relocate":
        from dexbench.tasks.relocate import cut_text

        rows.append(("relocate cut", cut_text(env.reference)))
    if env.reference.meta.get("source") in starts.ANCHORED_SOURCES:
        check = starts.settle_check(env)
        verdict = "rests" if check["rests"] else "FLAGGED: does not rest"
        rows.append(("settled start", f"re-anchored: moved {check['anchor_dz_cm']:+.1f} cm so the "
                     f"object touches the table; {verdict} (moves {check['drift_cm']:.1f} cm, turns "
                     f"{check['turn_deg']:.0f} deg in {starts.SETTLE_CHECK_S:g} s; limits "
                     f"{100 * starts.SETTLE_DRIFT:.0f} cm, {starts.SETTLE_TURN:.0f} deg)"))
    flags = reference_flags(task_id) if (env.family.name == "Relocate" or env.reference.meta.get(
        "source") in starts.ANCHORED_SOURCES) else []
    rows.append(("suites", "left out of the suites: " + "; ".join(flags) if flags
                 else "eligible (reference not flagged)"))
    rows += [(f"not in {name}", why) for name, why in _suite_removals(task_id)]
    return rows


def _suite_removals(task_id: str) -> list[tuple[str, str]]:
    """(suite, reason) for each suite that lists ``task_id`` as removed (e.g. no witness)."""
    from dexbench.suites import load_suite, suite_names

    return [(n, why) for n in suite_names() if (why := load_suite(n).removed.get(task_id))]


def _fragility_text(task_id: str, fingerprint: str) -> str:
    from dexbench.evaluation.fragility import fragility_for

    row = fragility_for(task_id)
    if row is None:
        return "not measured (python -m dexbench.evaluation.fragility --suite S)"
    stale = "" if row.get("fingerprint") == fingerprint else "; STALE: the task changed since"
    verdict = "FRAGILE: " if row["flips"] else ""
    return (f"{verdict}replay success flips in {row['flips']} of {row['k']} runs from a start moved "
            f"by {row['scale']:g}; final object shift <= {row['max_final_shift_cm']:.3g} cm "
            f"({row['file']}{stale})")


def _certificate_text(task_id: str, fingerprint: str | None = None) -> str:
    from dexbench.certify import certificate_for

    cert = certificate_for(task_id)
    if cert is None:
        return "no (no published certificate lists this task: `dexbench certify --tasks ID`)"
    if cert.get("stale") or (fingerprint and cert.get("fingerprint") not in (None, fingerprint)):
        why = cert.get("stale") or "the task's fingerprint differs from the certified one"
        return f"STALE — {why} ({cert['published_in']})"
    m = cert.get("metrics", {})
    margin = ", ".join(f"{k} {m[k]:.2f}" for k in ("final_distance_cm", "E_o_cm", "SR_o", "ADD_AUC")
                       if k in m)
    witness = cert.get("witness") or "oracle"
    verdict = f"yes (witness: {witness})" if cert["certified"] else "NO: no witness passed"
    from dexbench.certificates import BUDGET_S, witnessed

    kn = witnessed(cert)
    seeds = (f"; witnessed on {kn[0]}/{kn[1]} start seeds within {BUDGET_S:.0f} s"
             if kn and kn[1] > 1 else "")
    assets = "/".join(cert.get("object_asset") or ["?"])
    start = ("nominal start" if (cert.get("env_kwargs") or {}).get("start") == "nominal"
             else "start seed 0")
    planner = f", oracle seed {cert.get('seed')}" if cert.get("seed") is not None else ""
    return (f"{verdict} — {start}{planner}, {cert['attempts']} "
            f"attempt(s), {cert['wall_time_s']:.0f} s in all{seeds}; {margin + '; ' if margin else ''}"
            f"{assets} object mesh "
            f"({cert['published_in']})")


def _cmd_certify(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from dexbench import paths
    from dexbench.certify import certify, publish
    from dexbench.errors import DexBenchError
    from dexbench.evaluation import ConsoleProgress
    from dexbench.policies.oracle import OracleSettings

    suite = None
    if args.suite:
        from dexbench.suites import check_available, load_suite

        suite = load_suite(args.suite)
        task_ids = list(suite.split(args.split))
        check_available(suite, tuple(task_ids))
        name = suite.name if args.split is None else f"{suite.name}-{args.split}"
        if args.json and (args.split or suite.episodes != 1 or suite.seed != 0):
            raise DexBenchError(f"--json: suite {suite.name} (or a split) is not one seed-0 episode "
                                "per task; run `dexbench evaluate --policy oracle` instead")
    elif args.oracle_split:
        from dexbench.certify import oracle_split_tasks

        task_ids, name = oracle_split_tasks(args.oracle_split), f"dexycb-{args.oracle_split}"
    else:
        task_ids, name = list(args.tasks), "tasks"
    settings = OracleSettings()
    if args.samples:
        settings = replace(settings, samples=args.samples)
    if args.horizon:
        settings = replace(settings, horizon=args.horizon)
    out = args.out or paths.cache_dir() / "certify" / name
    from dexbench.certify import BUDGET_S

    certs = certify(task_ids, out, attempts=args.attempts, settings=settings, workers=args.workers,
                    resume=not args.fresh, progress=ConsoleProgress(),
                    retry_failed=args.retry_failed,
                    env_kwargs={"start": "nominal"} if args.nominal else None,
                    budget_s=BUDGET_S if args.budget is None else args.budget,
                    start_seeds=tuple(range(args.start_seeds)), oracle_first=bool(args.json))
    ok = sum(c["certified"] for c in certs.values())
    print(f"certified {ok} of {len(certs)} tasks; log: {out / 'certificates.jsonl'}")
    if args.start_seeds > 1:
        seen = sum(bool(c.get("witnessed")) for c in certs.values())
        print(f"witnessed (2 of 3 start seeds, or k >= 2n/3) {seen} of {len(certs)} tasks")
    if args.publish:
        print(f"wrote {publish(name, certs.values(), args.publish)}")
    if args.json:
        from dexbench.certify import oracle_report
        from dexbench.evaluation import write_json

        print(f"wrote {write_json(oracle_report(task_ids, certs, suite), args.json)}")
    return 0


def _fmt(value: Any, digits: int = 2) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    return f"{value:.{digits}f}"


def _progress(rec: dict[str, Any]) -> None:
    from dexbench.evaluation.summary import episode_text, is_failed

    line = (f"{rec['task_id']}  seed={rec['seed']}  {episode_text(rec['task_id'], rec['metrics'])}"
            f"  steps={rec['steps']}  ({rec['terminated_reason']})")
    if is_failed(rec):
        line += f"  FAILED: {rec['error'] or rec['terminated_reason']}"
    print(line, flush=True)


def _summary_table(summary: dict[str, Any]) -> str:
    """Plain-text tables of a summary: one per family with its own columns, then overall
    (`dexbench.evaluation.summary.table_sections`)."""
    from dexbench.evaluation.summary import table_sections

    sections = table_sections(summary)
    names = [name for _, _, rows in sections for name, _ in rows]
    name_w = max(len(n) for n in names)
    out = []
    for fam, cols, rows in sections:
        width = {c: max(len(c), 6) for c in cols}
        label = (fam or "all") if len(sections) > 1 else "task"
        head = f"{label:<{name_w}}  " + "  ".join(f"{c:>{width[c]}}" for c in cols) \
            + "  episodes  failed"
        lines = [head, "-" * len(head)]
        for name, block in rows:
            if name == "overall" and len(rows) > 1:
                lines.append("-" * len(head))
            cells = "  ".join(f"{_fmt(block.get(c)):>{width[c]}}" for c in cols)
            lines.append(f"{name:<{name_w}}  {cells}  {block['n_episodes']:>8}  "
                         f"{block['n_failed']:>6}")
        out.append("\n".join(lines))
    return "\n\n".join(out)


def _cmd_evaluate(args: argparse.Namespace) -> int:
    from dexbench.errors import DexBenchError
    from dexbench.evaluation import ConsoleProgress, evaluate, markdown_table, write_json
    from dexbench.evaluation.runner import check_resume

    if args.backend != "ray" and args.ray_address:  # (evaluate checks the Ray extra itself)
        raise DexBenchError("--ray-address needs --backend ray")
    check_resume(args.resume, args.store, cli=True)
    seed, episodes, suite = args.seed, args.episodes, None
    if args.suite:
        from dexbench.suites import check_available, load_suite

        suite = load_suite(args.suite)
        task_ids = list(suite.split(args.split))
        check_available(suite, tuple(task_ids))
        seed = suite.seed if seed is None else seed
        episodes = suite.episodes if episodes is None else episodes
        start = suite.start
        suite = {"name": suite.name if args.split is None else f"{suite.name}:{args.split}",
                 "version": suite.version}
    else:
        task_ids, start = args.task, None
    seed = 0 if seed is None else seed
    episodes = 1 if episodes is None else episodes
    env_kwargs: dict[str, Any] = {}
    from dexbench.tasks.starts import DEFAULT_START

    if start not in (None, DEFAULT_START):  # a suite on another start than the tasks' default
        env_kwargs["start"] = start
    if args.reward is not None:  # "" is refused (an empty spec), not the default
        env_kwargs["reward"] = args.reward
    if args.action_mode:
        env_kwargs["action_mode"] = args.action_mode
    if args.physics:
        env_kwargs["physics"] = args.physics
    if args.obs_mode not in (None, "state"):
        env_kwargs["obs_mode"] = args.obs_mode
    progress = None if args.quiet else ConsoleProgress(_progress)
    result = evaluate(task_ids, args.policy, episodes, seed, env_kwargs, progress=progress,
                      store=args.store, resume=args.resume, workers=args.workers,
                      step_timeout_s=args.step_timeout, suite=suite, backend=args.backend,
                      episode_timeout_s=args.episode_timeout, ray_address=args.ray_address,
                      batch=args.batch)
    print()
    print(_summary_table(result["summary"]))
    if args.store is not None:
        print(f"\nstored run {result['run_id']} in {args.store}")
    if args.json:
        path = write_json(result, args.json)
        md = Path(path).with_suffix(".md")
        md.write_text(markdown_table(result["summary"]) + "\n")
        print(f"\nwrote {path} and {md}")
    return _evaluate_status(result)


def _evaluate_status(result: dict[str, Any]) -> int:
    """0, or `EXIT_FAILED_EPISODES` with a one-line count on stderr when episodes failed."""
    from collections import Counter

    from dexbench.evaluation.summary import is_failed

    failed, total = result["summary"]["failed_episodes"], len(result["episodes"])
    if not failed:
        return 0
    reasons = Counter(str(r["terminated_reason"]) for r in result["episodes"] if is_failed(r))
    detail = ", ".join(f"{n} {why}" for why, n in sorted(reasons.items()))
    print(f"dexbench: {failed} of {total} episodes failed ({detail})", file=sys.stderr)
    return EXIT_FAILED_EPISODES


def _cmd_report(args: argparse.Namespace) -> int:
    from dexbench.errors import DexBenchError
    from dexbench.evaluation import markdown_table, read_json, summarise
    from dexbench.evaluation.store import ResultsStore, is_store

    path = args.results
    if not path.is_file():
        raise DexBenchError(f"{path}: no such file: pass a JSON report or a SQLite store")
    if is_store(path):
        with ResultsStore(path) as db:
            if args.runs:
                print("| run | created | policy | suite | tasks | episodes | stored |")
                print("|---:|---|---|---|---:|---:|---:|")
                for r in db.runs():
                    suite = f"{r['suite']['name']} v{r['suite']['version']}" if r["suite"] else "–"
                    print(f"| {r['run_id']} | {r['created']} | `{r['policy']}` | {suite} | "
                          f"{len(r['tasks'])} | {r['episodes']} | {r['n_episodes']} |")
                return 0
            run_id = args.run if args.run is not None else db.latest_run()
            if run_id is None:
                raise DexBenchError(f"{path} holds no runs yet")
            run = db.run(run_id)
            episodes = db.episodes(run_id)
        expected = len(run["tasks"]) * run["episodes"]
        suite = f", suite {run['suite']['name']} v{run['suite']['version']}" if run["suite"] else ""
        note = "" if len(episodes) >= expected else f" (incomplete: {len(episodes)} of {expected})"
        print(f"Run {run_id} of {path.name}: policy `{run['policy']}`{suite}, seed {run['seed']}, "
              f"{run['episodes']} episode(s) per task, {run['created']}{note}")
        print(_provenance_text(run.get("provenance"), episodes) + "\n")
        if not episodes:
            print("(no episodes stored yet)")
            return 0
        summary = summarise(episodes)
    else:
        if args.run is not None or args.runs:
            raise DexBenchError(f"{path} is a JSON report, not a store: --run/--runs need a store")
        try:
            data = read_json(path)
        except ValueError as exc:
            raise DexBenchError(f"{path} is neither a SQLite store nor a JSON report ({exc})") from None
        if data.get("episodes"):
            summary = summarise(data["episodes"])
        elif "summary" in data:
            summary = data["summary"]
        else:
            raise DexBenchError(f"{path} has no episodes or summary: pass evaluate --json output")
        cfg = data.get("config", {})
        if cfg:
            print(f"{path.name}: policy `{cfg.get('policy')}`, seed {cfg.get('seed')}, "
                  f"{cfg.get('episodes')} episode(s) per task")
            print(_provenance_text(cfg.get("provenance"), data.get("episodes", [])) + "\n")
    print(markdown_table(summary))
    print("\nmean [95% bootstrap CI over episodes, 2000 resamples, seed 0]")
    return 0


def _provenance_text(prov: Any, episodes: Sequence[dict[str, Any]]) -> str:
    """A few lines on where a result came from: versions, commit, CPU, task fingerprints."""
    if not isinstance(prov, dict):
        return "provenance: none recorded (a result from before dexbench recorded it)"
    commit = prov.get("git_commit")
    where = f"git {commit[:12]}{', dirty' if prov.get('git_dirty') else ''}" if commit \
        else "not a git checkout"
    py = prov.get("python") or {}
    versions = ", ".join(f"{k} {v or '-'}" for k, v in (prov.get("packages") or {}).items())
    cpu = prov.get("cpu") or {}
    threads = ", ".join(f"{k.split('_')[0]}={v or '-'}" for k, v in (prov.get("threads") or {}).items())
    return "\n".join([
        f"provenance: dexbench {prov.get('dexbench_version')} ({where}); "
        f"{py.get('implementation')} {py.get('version')}; {prov.get('os')}",
        f"  versions: {versions}",
        f"  CPU: {cpu.get('model')} ({cpu.get('machine')}, {cpu.get('count')} cores; "
        f"{' '.join(cpu.get('flags') or []) or 'no SIMD flags known'}); threads {threads}",
        f"  tasks: {_fingerprint_text(prov, episodes)}"])


def _fingerprint_text(prov: dict[str, Any], episodes: Sequence[dict[str, Any]]) -> str:
    from collections import Counter

    from dexbench.evaluation.provenance import tasks_info

    tasks = tasks_info(episodes)
    for tid, block in (prov.get("tasks") or {}).items():  # a JSON report's own block first
        if isinstance(block, dict):
            tasks[tid] = {**tasks.get(tid, {}), **{k: v for k, v in block.items() if v is not None}}
    known = sum(b.get("fingerprint") is not None for b in tasks.values())
    meshes = Counter(str(b.get("object_mesh")) for b in tasks.values() if b.get("object_mesh"))
    mesh_text = ", ".join(f"{n} {m}" for m, n in sorted(meshes.items())) or "unknown"
    return f"{known} of {len(tasks)} fingerprinted; object meshes: {mesh_text}"


def _cmd_data(args: argparse.Namespace) -> int:
    if args.data_command == "export":
        return _cmd_data_export(args)
    from dexbench import paths
    from dexbench.references.importers import default_out, import_references

    out = args.out if args.out is not None else default_out(args.format)
    written, failures = import_references(args.format, args.path, out)
    for name, error in failures:
        print(f"failed  {name}: {error}", file=sys.stderr)
    print(f"imported {len(written)} references into {out} ({len(failures)} failed)")
    registered = [d.resolve() for d in paths.imported_dirs()]
    if written and out.resolve().parent not in registered:
        print(f"note: add {out.parent} to DEXBENCH_IMPORTED to register them as tasks")
    return 0 if written or not failures else 2


def _cmd_data_export(args: argparse.Namespace) -> int:
    from dexbench.evaluation.minari_export import export_minari

    out = export_minari(args.task, args.policy, args.episodes, args.seed,
                        dataset_id=args.dataset_id, root=args.root, overwrite=args.overwrite,
                        author=args.author, code_permalink=args.code_permalink)
    print(f"wrote {out.dataset_id}: {out.episodes} episodes, {out.steps} steps, seeds "
          f"{out.seeds[0]}..{out.seeds[-1]}, success {_fmt(out.success)} ({out.path})")
    return 0


def _cmd_ablate(args: argparse.Namespace) -> int:
    from dexbench.evaluation.ablate import ablate, write_report

    if args.suite:
        from dexbench.suites import check_available, load_suite

        suite = load_suite(args.suite)
        check_available(suite, suite.tasks)
        tasks = list(suite.tasks)
    else:
        from dexbench.evaluation.task_ids import normalise_task_ids

        tasks = normalise_task_ids(args.tasks)
    ablate(tasks, args.rewards, args.steps, list(range(args.seeds)), args.out,
           eval_every=args.eval_every, eval_seeds=args.eval_seeds, curve_seeds=args.curve_seeds,
           action_mode=args.action_mode, num_envs=args.num_envs, log_std_init=args.log_std_init,
           normalize=args.normalize)
    table, plot = write_report(args.out)
    print(table.read_text())
    print(f"wrote {table}" + (f" and {plot}" if plot else ""))
    return 0


def _cmd_leaderboard(args: argparse.Namespace) -> int:
    from dexbench.leaderboard import build

    result = build(args.root, check=args.check)
    for sub in result.accepted:
        overall = sub.summary["overall"]
        low, high = overall["ci95"]["success"]
        print(f"accepted  {sub.suite}/{sub.entry}: success {_fmt(overall['success'])} "
              f"[{_fmt(low)}, {_fmt(high)}]")
    for folder, reason in result.rejected:
        print(f"rejected  {folder}: {reason}", file=sys.stderr)
    for path in result.stale:
        print(f"{path} is out of date: run `dexbench leaderboard build`", file=sys.stderr)
    if result.plots_skipped:
        print(f"plots skipped: {result.plots_skipped}")
    if not args.check:
        pages = (f"wrote {', '.join(map(str, result.written))}" if result.written
                 else f"{args.root / 'README.md'} and index.html unchanged")
        print(f"{pages}; {len(result.plots)} plots in {args.root / 'plots'}")
    return 0 if result.ok else 1


def _add_video(sub: Any) -> None:
    """``dexbench video ID --policy P --out f.mp4``: one episode as a video."""
    v = sub.add_parser("video", help="record one episode of a policy as a video (mp4, gif)")
    v.add_argument("task_id", metavar="ID")
    v.add_argument("--policy", default="replay", help="a policy spec (as evaluate's; default replay)")
    v.add_argument("--out", type=Path, required=True, help="the video file (.mp4 or .gif)")
    v.add_argument("--seed", type=int, default=0, help="the episode's start seed (default 0)")
    v.add_argument("--width", type=_positive_int, default=640)
    v.add_argument("--height", type=_positive_int, default=480)
    v.add_argument("--camera", default="front", help="a scene camera: front or side")
    v.add_argument("--fps", type=float, default=None, help="frames per second (default 40)")


def _cmd_video(args: argparse.Namespace) -> int:
    from dexbench.evaluation.task_ids import normalise_task_ids
    from dexbench.evaluation.video import record_video

    (tid,) = normalise_task_ids([args.task_id])
    rec = record_video(tid, args.policy, args.out, seed=args.seed, width=args.width,
                       height=args.height, camera=args.camera, fps=args.fps)
    status = f"failed: {rec['error']}" if rec["error"] else f"success {_fmt(rec['metrics']['success'])}"
    print(f"wrote {rec['video']}: {rec['frames']} frames, {rec['steps']} steps, {status}")
    return 0


COMMANDS = {"list": _cmd_list, "info": _cmd_info, "evaluate": _cmd_evaluate, "data": _cmd_data,
            "ablate": _cmd_ablate, "report": _cmd_report, "certify": _cmd_certify,
            "leaderboard": _cmd_leaderboard, "video": _cmd_video}


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``dexbench`` console script; returns the exit code."""
    args = _parser().parse_args(argv)
    from dexbench.errors import DexBenchError

    _terminate_like_interrupt()
    try:
        return COMMANDS[args.command](args)
    except DexBenchError as exc:
        print(f"dexbench: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # e.g. `dexbench list | head`
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except (OSError, ValueError, ImportError) as exc:
        print(f"dexbench: error: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 2
    except _Terminated:
        print("dexbench: terminated (SIGTERM)", file=sys.stderr)
        return 143
    except KeyboardInterrupt:
        print("dexbench: interrupted", file=sys.stderr)
        return 130


class _Terminated(KeyboardInterrupt):
    """SIGTERM, raised in the main thread so that cleanup runs as for Ctrl-C."""


def _terminate_like_interrupt() -> None:
    """Turn SIGTERM into `_Terminated`: the store is checkpointed and closed and the workers are
    stopped on the way out (Python's default SIGTERM action skips all cleanup)."""
    import signal
    import threading

    def handler(signum: int, frame: Any) -> None:
        raise _Terminated

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, handler)


if __name__ == "__main__":
    sys.exit(main())
