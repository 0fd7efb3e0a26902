"""Learning check of the value-based methods on Box Pushing (paper Figure 7 setting).

Trains each method over several seeds (vmapped, one process per method) with the paper's preset,
then prints the final evaluation return of every seed against the optimum and writes the run
directories (metrics, curves) under ``--out``. A combined plot of all methods is drawn too.

    python benchmarks/learn_value_based.py --env box-pushing-8x8 --seeds 5 --episodes 40000

Acceptance (issue 3): Mac-Cen-Q, MacDec-DDRQN and Mac-Dec-Q reach >= 0.9 x optimal in >= 4/5
seeds; the primitive-action Dec-HDRQN and Cen-Q stay below 0.5 x optimal.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from macmarl import plots
from macmarl.experiment import make_env, resolve_config, train

METHODS = [
    ("mac-cen-q", False, ">= 0.9"),
    ("mac-dec-ddrqn", False, ">= 0.9"),
    ("mac-dec-q", False, ">= 0.9"),
    ("mac-dec-q", True, "< 0.5"),  # Dec-HDRQN
    ("mac-cen-q", True, "< 0.5"),  # primitive Cen-Q
]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--env", default="box-pushing-8x8")
    p.add_argument("--seeds", type=int, default=5)
    p.add_argument("--episodes", type=int, default=40_000)
    p.add_argument("--only", nargs="*", help="labels to run, e.g. mac-cen-q mac-dec-q-primitive")
    p.add_argument("--out", default="runs/learn-value-based")
    args = p.parse_args()
    out = Path(args.out)
    curves, results = {}, []
    for algo, primitive, bar in METHODS:
        label = algo + ("-primitive" if primitive else "")
        if args.only and label not in args.only:
            continue
        cfg = resolve_config(args.env, algo, overrides={"total_episodes": args.episodes}, primitive=primitive)
        optimal = make_env(cfg).optimal_return
        res = train(cfg, seeds=range(args.seeds), out=out / f"{args.env}-{label}")
        final = res.final_returns()
        ratio = final / optimal
        passed = int(np.sum(ratio >= 0.9)) if bar.startswith(">=") else int(np.sum(ratio < 0.5))
        row = {"env": args.env, "method": label, "episodes": args.episodes, "seeds": args.seeds,
               "final_eval_return": [round(float(x), 3) for x in final], "mean": round(float(final.mean()), 3),
               "fraction_of_optimal": [round(float(x), 3) for x in ratio], "bar": f"{bar} x optimal",
               "seeds_meeting_bar": passed, "wall_s": round(res.wall_s, 1)}
        print(json.dumps(row), flush=True)
        results.append(row)
        curves[label] = res.rows
        plots.learning_curve(curves, out / f"{args.env}-value-based.png", title=f"value-based, {args.env}",
                             optimal=optimal, smooth=10)
    (out / f"{args.env}-summary.json").write_text(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
