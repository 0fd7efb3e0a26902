"""Learning check of the actor-critic methods and macro-action PPO on Box Pushing (paper Figures 9–10 setting).

Trains each (env, method) pair over several seeds (vmapped in one process) with its preset from
``configs/`` (spec §11), prints the final evaluation return of every seed against the optimum,
the wall time, and writes the run directories (metrics CSV, learning curves, ``result.json``)
under ``--out``. ``--set field=value`` overrides a config field in every run (e.g. the
``ref_collection=true`` switch); the override is appended to the run's name.

    python benchmarks/learn_actor_critic.py --seeds 5 --episodes 40000
    python benchmarks/learn_actor_critic.py --only 6x6:mac-cac 6x6:mac-iaicc --episodes 1000
    python benchmarks/learn_actor_critic.py --only 6x6:mac-mappo 6x6:mac-iaicc --seeds 20 --first-seed 100

Acceptance (issue 4): on 6x6 Mac-CAC and Mac-IAICC reach >= 0.9 x optimal in >= 4/5 seeds; on
10x10 and 14x14 Mac-IAICC reaches >= 0.85 x optimal in >= 4/5 seeds; primitive IAC and CAC on 6x6
stay below 0.5 x optimal. Mac-IAC (6x6) and Naive Mac-IACC (10x10, 14x14) are reported for
comparison without a bar. Issue 14: Mac-MAPPO reaches >= 0.9 x optimal in >= 16/20 seeds on 6x6,
10x10 and 14x14 (Mac-IPPO on 6x6 without a bar).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from macmarl.config import parse_overrides
from macmarl.experiment import make_env, resolve_config, train
from macmarl.runs import read_metrics
from macmarl.scores import score

# (grid size, algorithm, primitive, bar as (comparison, fraction of optimal) or None)
RUNS = [
    (6, "mac-cac", False, (">=", 0.9)),
    (6, "mac-iaicc", False, (">=", 0.9)),
    (6, "mac-iac", False, None),
    (6, "mac-iac", True, ("<", 0.5)),
    (6, "mac-cac", True, ("<", 0.5)),
    (10, "mac-iaicc", False, (">=", 0.85)),
    (10, "naive-mac-iacc", False, None),
    (14, "mac-iaicc", False, (">=", 0.85)),
    (14, "naive-mac-iacc", False, None),
    # macro-action PPO (issue 14): the bar for mac-mappo is 0.9 x optimal on every size
    (6, "mac-mappo", False, (">=", 0.9)),
    (6, "mac-ippo", False, None),
    (10, "mac-mappo", False, (">=", 0.9)),
    (14, "mac-mappo", False, (">=", 0.9)),
]


def bar_history(rows: list[dict], seeds: range, optimal: float, frac: float) -> dict:
    """Per seed: the first training episode whose evaluation reached ``frac`` x ``optimal`` (None if
    never) and how many of its last 10 evaluations did (:func:`macmarl.scores.score`)."""
    s = score(rows, list(seeds), optimal, bar=frac)
    return {"first_episode_at_bar": list(s["first_reached"].values()), "last10_at_bar": list(s["last_at_bar"].values())}


def label(size: int, algo: str, primitive: bool) -> str:
    return f"{size}x{size}:{algo}{'-primitive' if primitive else ''}"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seeds", type=int, default=5)
    p.add_argument("--first-seed", type=int, default=0, help="seeds are first-seed .. first-seed + seeds - 1")
    p.add_argument("--episodes", type=int, default=40_000)
    p.add_argument("--only", nargs="*", help="labels to run, e.g. 6x6:mac-cac 6x6:mac-iac-primitive")
    p.add_argument("--set", nargs="*", default=[], metavar="FIELD=VALUE",
                   help="config overrides for every run, e.g. ref_collection=true")
    p.add_argument("--out", default="runs/learn-actor-critic")
    args = p.parse_args()
    out = Path(args.out)
    overrides = {"total_episodes": args.episodes, **parse_overrides(args.set)}
    tag = "".join(f"+{k}={v}" for k, v in parse_overrides(args.set).items())
    tag += f"+seeds{args.first_seed}-{args.first_seed + args.seeds - 1}" if args.first_seed else ""
    seeds = range(args.first_seed, args.first_seed + args.seeds)
    for size, algo, primitive, bar in RUNS:
        name = label(size, algo, primitive)
        if args.only and name not in args.only:
            continue
        env = f"box-pushing-{size}x{size}"
        cfg = resolve_config(env, algo, overrides=overrides, primitive=primitive)
        optimal = make_env(cfg).optimal_return
        run_dir = out / (name.replace(":", "-") + tag)
        res = train(cfg, seeds=seeds, out=run_dir)
        final = res.final_returns()
        ratio = final / optimal
        row = {"run": name + tag, "episodes": args.episodes, "seeds": list(seeds), "optimal": round(optimal, 3),
               "final_eval_return": [round(float(x), 3) for x in final], "mean": round(float(final.mean()), 3),
               "fraction_of_optimal": [round(float(x), 3) for x in ratio],
               "best_eval_return": [round(float(x), 3) for x in res.best_return], "wall_s": round(res.wall_s, 1)}
        if bar is not None:
            op, frac = bar
            met = ratio >= frac if op == ">=" else ratio < frac
            row.update(bar=f"{op} {frac} x optimal", seeds_meeting_bar=int(np.sum(met)))
            if op == ">=":
                row.update(bar_history(read_metrics(run_dir), seeds, optimal, frac))
        print(json.dumps(row), flush=True)
        (run_dir / "result.json").write_text(json.dumps(row, indent=2))


if __name__ == "__main__":
    main()
