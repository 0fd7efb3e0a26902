"""The ``macmarl`` command: a thin shell over the library."""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from pathlib import Path
from typing import Any, Callable, Sequence

from macmarl.envs.core import MacroEnv, Policy
from macmarl.errors import MacmarlError


class CliError(MacmarlError):
    """A user error: printed as one line, exit status 2."""


def _make_env(name: str, primitive: bool = False) -> MacroEnv:
    from macmarl.envs import make

    return make(name, primitive=primitive)


def _policy(env: MacroEnv, kind: str, seed: int) -> Policy:
    from macmarl.envs.policies import RandomPolicy

    if kind == "random":
        return RandomPolicy(seed)
    try:
        return env.optimal_policy()
    except NotImplementedError as err:
        raise CliError(f"{err}; use --policy random") from None


def cmd_envs(args: argparse.Namespace) -> None:
    from macmarl.envs import make, names

    rows = []
    for name in names():
        env = make(name)
        rows.append({
            "name": name,
            "agents": env.num_agents,
            "num_actions": list(env.num_actions),
            "obs_sizes": list(env.obs_sizes),
            "state_size": env.state_size,
            "horizon": env.horizon,
            "discount": env.discount,
            "optimal_return": env.optimal_return,
        })
    if args.json:
        print(json.dumps({"envs": rows}))
        return
    header = f"{'name':<22} {'agents':>6}  {'actions':<14} {'obs':<14} {'state':>5} {'horizon':>7} {'optimal':>9}"
    print(header)
    print("-" * len(header))
    for r in rows:
        opt = "" if r["optimal_return"] is None else f"{r['optimal_return']:.4f}"
        print(
            f"{r['name']:<22} {r['agents']:>6}  {_join(r['num_actions']):<14} {_join(r['obs_sizes']):<14} "
            f"{r['state_size']:>5} {r['horizon']:>7} {opt:>9}"
        )
    print("\nEvery env also has a primitive-action variant: make(name, primitive=True) / --primitive.")


def _join(values: list[int]) -> str:
    return ",".join(map(str, values)) if len(set(values)) > 1 else f"{values[0]} each"


def cmd_rollout(args: argparse.Namespace) -> None:
    import numpy as np

    from macmarl.envs.rollout import policy_returns, random_returns
    from macmarl.plots import standard_error

    env = _make_env(args.env, args.primitive)
    if args.episodes < 1:
        raise CliError("--episodes must be at least 1")
    if args.policy == "random":
        returns = random_returns(env, args.seed, args.episodes)
    else:
        returns = policy_returns(env, _policy(env, args.policy, args.seed), args.seed, args.episodes)
    result = {
        "env": env.name,
        "primitive": env.primitive,
        "policy": args.policy,
        "episodes": args.episodes,
        "discount": env.discount,
        "mean_return": float(np.mean(returns)),
        "stderr": float(standard_error(returns)),
        "min_return": float(np.min(returns)),
        "max_return": float(np.max(returns)),
        "optimal_return": env.optimal_return,
    }
    if args.json:
        print(json.dumps(result))
        return
    print(f"{env.name} ({'primitive' if env.primitive else 'macro'} actions), policy {args.policy}, "
          f"{args.episodes} episodes, discount {env.discount}")
    print(f"  mean {result['mean_return']:.4f} ± {result['stderr']:.4f} (s.e.)   "
          f"min {result['min_return']:.4f}   max {result['max_return']:.4f}")
    if env.optimal_return is not None:
        print(f"  optimal return {env.optimal_return:.4f}")


def _is_run(path: str) -> bool:
    return (Path(path) / "config.yaml").is_file()


def cmd_render(args: argparse.Namespace) -> None:
    from macmarl.envs.render import episode_frames, save_gif

    if _is_run(args.env):
        from macmarl.experiment import LearnedPolicy, make_env, restore

        cfg, algo, states, seeds = restore(args.env, args.params)
        env = make_env(cfg)
        state = jax_index(states, seeds.index(args.run_seed) if args.run_seed in seeds else 0)
        policy: Policy = LearnedPolicy(algo, state, args.seed)
    else:
        env = _make_env(args.env, args.primitive)
        policy = _policy(env, args.policy, args.seed)
    frames, ret = episode_frames(env, policy, args.seed)
    path = save_gif(frames, args.out, fps=args.fps)
    print(f"wrote {path} ({len(frames)} frames, discounted return {ret:.4f})")


def jax_index(tree: Any, i: int) -> Any:
    import jax

    return jax.tree.map(lambda x: x[i], tree)


def cmd_train(args: argparse.Namespace) -> None:
    from macmarl.config import parse_overrides
    from macmarl.experiment import config_of_run, resolve_config, train

    if args.devices is not None and (args.procs or 1) > 1:
        raise CliError("--devices works in one process; drop --procs or --devices")
    if args.resume is not None:
        given = [flag for flag, value in (("ENV", args.env), ("ALGO", args.algo), ("--seeds", args.seeds),
                                          ("--seed", args.seed), ("--episodes", args.episodes),
                                          ("--config", args.config), ("--set", args.set), ("--out", args.out),
                                          ("--primitive", args.primitive or None)) if value is not None]
        if given:
            raise CliError(f"--resume takes the config and seeds from the run; drop {', '.join(given)}")
        cfg, seeds = config_of_run(args.resume)
        out = args.resume
    else:
        if args.env is None or args.algo is None:
            raise CliError("give ENV and ALGO (e.g. `macmarl train box-pushing-6x6 mac-iaicc`), or --resume RUN")
        overrides: dict[str, Any] = parse_overrides(args.set or [])
        if args.episodes is not None:
            overrides["total_episodes"] = args.episodes
        n_seeds = 1 if args.seeds is None else args.seeds
        if n_seeds < 1:
            raise CliError("--seeds must be at least 1")
        cfg = resolve_config(args.env, args.algo, args.config, overrides, primitive=args.primitive)
        first = args.seed or 0
        seeds = list(range(first, first + n_seeds))
        out = args.out
        if out is None:
            out = Path("runs") / f"{cfg.env}{'-primitive' if cfg.primitive else ''}-{cfg.algo}-{time.strftime('%Y%m%d-%H%M%S')}"
    if args.procs is not None and args.procs > 1:
        if args.resume is not None:
            raise CliError("--resume continues a run with the processes it was started with; drop --procs")
        if args.log:
            raise CliError("--log works with one process; drop --procs or --log")
        from macmarl.blocks import train_in_processes

        result = train_in_processes(cfg, seeds, out, args.procs, checkpoint_every=args.checkpoint_every,
                                    progress=not args.quiet)
    else:
        result = train(cfg, seeds, out=out, progress=not args.quiet, resume=args.resume is not None,
                       checkpoint_every=args.checkpoint_every, loggers=args.log or (), devices=args.devices)
    final = result.final_returns()
    summary = {
        "run": str(result.out), "env": cfg.env, "algo": cfg.algo, "seeds": seeds,
        "episodes": cfg.total_episodes, "final_eval_return_mean": float(final.mean()),
        "final_eval_return_per_seed": final.tolist(), "best_eval_return_per_seed": result.best_return.tolist(),
        "wall_s": round(result.wall_s, 2), "already_complete": bool(result.extra.get("already_complete")),
    }
    if args.json:
        print(json.dumps(summary))
        return
    optimal = _make_env(cfg.env, cfg.primitive).optimal_return
    if summary["already_complete"]:
        print(f"{result.out} is already complete; nothing to resume")
    print(f"\n{cfg.algo} on {cfg.env}: final evaluation return {final.mean():.3f} "
          f"(per seed: {', '.join(f'{r:.2f}' for r in final)})"
          + (f"; optimal {optimal:.3f}" if optimal is not None else ""))
    print(f"{len(seeds)} seed(s) x {cfg.total_episodes} episodes in {result.wall_s:.1f} s; run directory {result.out}")


def _print_outcomes(outcomes: list[Any]) -> None:
    for o in outcomes:
        returns = ", ".join(f"{r:.2f}" for r in o.final_returns)
        print(f"{o.name}: {o.action}; final eval return per seed: {returns} ({o.out})")


def cmd_sweep(args: argparse.Namespace) -> None:
    from macmarl import sweep

    loaded = sweep.load_sweep(args.sweep, args.out)
    if args.list:
        for job in loaded.jobs:
            print(f"{job.name}  seeds {list(job.seeds)}  {job.config.total_episodes} episodes  -> {job.out}")
        return
    outcomes = sweep.run(list(loaded.jobs), ray=args.ray, checkpoint_every=args.checkpoint_every,
                         max_retries=args.max_retries, devices=args.devices)
    if args.json:
        print(json.dumps({"out": str(loaded.out), "jobs": [
            {"name": o.name, "run": str(o.out), "action": o.action, "final_eval_return_per_seed": list(o.final_returns)}
            for o in outcomes]}))
        return
    _print_outcomes(outcomes)
    print(f"{len(outcomes)} job(s) complete under {loaded.out}")


def cmd_reproduce(args: argparse.Namespace) -> None:
    from macmarl.reproduce import reproduce

    done = reproduce(args.figure, seeds=args.seeds, episodes_scale=args.episodes_scale, out=args.out, ray=args.ray,
                     checkpoint_every=args.checkpoint_every, devices=args.devices)
    if args.json:
        print(json.dumps({"figure": str(done.figure), "table_md": str(done.table_md),
                          "table_csv": str(done.table_csv)}))
        return
    print(done.table_md.read_text())
    print(f"wrote {done.figure}, {done.table_md} and {done.table_csv}")


def cmd_info(args: argparse.Namespace) -> None:
    from macmarl.info import describe, format_text

    doc = describe(args.run, args.reference)
    print(json.dumps(doc) if args.json else format_text(doc))


def cmd_eval(args: argparse.Namespace) -> None:
    import jax
    import numpy as np

    from macmarl.experiment import restore

    cfg, algo, states, seeds = restore(args.run, args.params)
    cfg_eval = dataclasses.replace(cfg, eval_episodes=args.episodes)
    from macmarl.experiment import build_algo

    algo = build_algo(cfg_eval)
    keys = jax.vmap(jax.random.PRNGKey)(jax.numpy.asarray(seeds) + 10_000)
    returns = np.asarray(jax.jit(jax.vmap(algo.evaluate))(states, keys))
    result = {"run": args.run, "params": args.params, "episodes": args.episodes, "seeds": seeds,
              "eval_return_per_seed": returns.tolist(), "eval_return_mean": float(returns.mean())}
    if args.json:
        print(json.dumps(result))
        return
    print(f"{cfg.algo} on {cfg.env} ({args.params} parameters, {args.episodes} episode(s) per seed)")
    for s, r in zip(seeds, returns):
        print(f"  seed {s}: {r:.4f}")
    print(f"  mean {returns.mean():.4f}")


def cmd_plot(args: argparse.Namespace) -> None:
    from macmarl import plots, runs

    if args.labels and len(args.labels) != len(args.runs):
        raise CliError(f"give one label per run: {len(args.runs)} run(s), {len(args.labels)} label(s)")
    curves, envs = {}, []
    for i, run in enumerate(args.runs):
        cfg = runs.load_config(run)["config"]
        label = args.labels[i] if args.labels else cfg["algo"] + ("-primitive" if cfg.get("primitive") else "")
        if label in curves:
            label = f"{label} ({Path(run).name})"
        curves[label] = runs.read_metrics(run)
        envs.append((cfg["env"], bool(cfg.get("primitive"))))
    optimal = _make_env(*envs[0]).optimal_return
    title = args.title if args.title is not None else ", ".join(dict.fromkeys(e for e, _ in envs))
    out = plots.learning_curve(curves, args.out, title=title, optimal=optimal, smooth=args.smooth)
    print(f"wrote {out} ({len(curves)} curve(s), mean ± s.e. over seeds)")


_PRESET_COLUMNS = {  # algo -> short column heading of the `macmarl presets` table
    "mac-dec-q": "Dec-Q", "mac-cen-q": "Cen-Q", "mac-dec-ddrqn": "DDRQN", "parallel-mac-dec-ddrqn": "Par-DDRQN",
    "mac-iac": "IAC", "mac-cac": "CAC", "naive-mac-iacc": "Naive", "mac-iaicc": "IAICC",
    "mac-ippo": "IPPO", "mac-mappo": "MAPPO",
}


def cmd_presets(args: argparse.Namespace) -> None:
    from macmarl.experiment import CONFIG_DIR, presets
    from macmarl.figures import figures

    rows = []
    for env, name in presets():
        algo = name.removesuffix("-primitive")
        rows.append({"env": env, "name": name, "algo": algo, "primitive": name != algo,
                     "path": str(CONFIG_DIR / env / f"{name}.yaml")})
    figs = figures()
    if args.json:
        print(json.dumps({"presets": rows, "figures": [_figure_json(f) for f in figs]}))
        return
    _print_preset_table(rows)
    _print_figures(figs)


def _print_preset_table(rows: list[dict]) -> None:
    """One line per env, one column per algorithm: M (macro-action preset), P (primitive), -."""
    from macmarl.envs import names
    from macmarl.figures import natural_key

    known = set(names())
    by_env: dict[str, dict[str, str]] = {}
    others = []
    for r in rows:
        if r["env"] not in known or r["algo"] not in _PRESET_COLUMNS:
            others.append(r)
            continue
        cell = by_env.setdefault(r["env"], {})
        cell[r["algo"]] = "".join(sorted(cell.get(r["algo"], "") + ("P" if r["primitive"] else "M")))
    print("Presets: configs/<env>/<algo>[-primitive].yaml, used by `macmarl train ENV ALGO [--primitive]`")
    print("(M = macro-action method, P = its primitive-action baseline, - = none)\n")
    width = max((len(e) for e in by_env), default=3)
    header = f"{'env':<{width}}  " + " ".join(f"{h:>9}" for h in _PRESET_COLUMNS.values())
    print(header)
    print("-" * len(header))
    for env in sorted(by_env, key=natural_key):
        marks = ("+".join(by_env[env].get(a, "-")) for a in _PRESET_COLUMNS)
        print(f"{env:<{width}}  " + " ".join(f"{m:>9}" for m in marks))
    print("\n" + _wrapped("columns:", (f"{h} = {a}" for a, h in _PRESET_COLUMNS.items()), indent=0))
    if others:
        print("\nOther presets (give them with --config):")
        for r in others:
            print(f"  {_shown(Path(r['path']))}")


def _print_figures(figs: list[Any]) -> None:
    print("\nFigures of the paper: configs/figures/<name>.yaml (macmarl.figures.load_figure)")
    for f in figs:
        print(f"\n{f.name:<6} {f.title}")
        print(f"       {len(f.panels)} panels x {len(f.methods)} methods, {len(f.seeds)} seeds")
        print(_wrapped("methods:", (m.label for m in f.methods)))
        for i, row in enumerate(f.rows):
            print(_wrapped(f"row {i + 1}:", (f"{p.env} ({_episodes(p.episodes)})" for p in row)))


def _shown(path: Path) -> str:
    """``path`` relative to the working directory where it lies below it, else absolute."""
    try:
        return str(path.relative_to(Path.cwd()))
    except ValueError:
        return str(path)


def _episodes(n: int) -> str:
    return f"{n // 1000}k" if n % 1000 == 0 else str(n)


def _wrapped(head: str, items: Any, indent: int = 7) -> str:
    """``head`` then the comma-joined ``items``, wrapped at 100 columns under the first item."""
    import textwrap

    first = " " * indent + f"{head:<9}"
    return textwrap.fill(", ".join(items), width=100, initial_indent=first, subsequent_indent=" " * len(first),
                         break_on_hyphens=False)


def _figure_json(figure: Any) -> dict:
    return {
        "name": figure.name, "title": figure.title, "path": str(figure.source), "seeds": list(figure.seeds),
        "methods": [{"label": m.label, "algo": m.algo, "primitive": m.primitive, "set": dict(m.overrides)}
                    for m in figure.methods],
        "rows": [[{"env": p.env, "episodes": p.episodes, "title": p.title, "line": p.line, "line_kind": p.line_kind}
                  for p in row] for row in figure.rows],
    }


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="macmarl",
        description="Asynchronous macro-action multi-agent RL: environments, training, evaluation.",
    )
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    s = sub.add_parser("envs", help="list the registered environments")
    s.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    s.set_defaults(func=cmd_envs)

    def env_args(s: argparse.ArgumentParser, what: str = "environment name (see `macmarl envs`)") -> None:
        s.add_argument("env", metavar="ENV", help=what)
        s.add_argument("--policy", choices=["random", "optimal"], default="random",
                       help="uniform random actions, or the spec's scripted optimum (default: random)")
        s.add_argument("--primitive", action="store_true", help="use the primitive-action variant")
        s.add_argument("--seed", type=int, default=0, help="random seed (default: 0)")

    s = sub.add_parser("rollout", help="run a policy and report its discounted returns")
    env_args(s)
    s.add_argument("--episodes", type=int, default=100, help="number of episodes (default: 100)")
    s.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    s.set_defaults(func=cmd_rollout)

    s = sub.add_parser("render", help="draw one episode (of a policy, or of a trained RUN) as a GIF")
    env_args(s, "environment name (see `macmarl envs`), or a RUN directory of `macmarl train`")
    s.add_argument("--out", default="episode.gif", help="output GIF path (default: episode.gif)")
    s.add_argument("--fps", type=float, default=4.0, help="frames per second (default: 4)")
    s.add_argument("--params", choices=["final", "best"], default="final",
                   help="with a RUN directory: which saved parameters to use (default: final)")
    s.add_argument("--run-seed", type=int, default=0, help="with a RUN directory: which trained seed to show")
    s.set_defaults(func=cmd_render)

    from macmarl.experiment import ALGOS

    from macmarl.experiment import DEFAULT_CHECKPOINT_EVERY
    from macmarl.loggers import KINDS

    s = sub.add_parser("train", help="train an algorithm on an environment over several seeds, or resume a run")
    s.add_argument("env", metavar="ENV", nargs="?", help="environment name (see `macmarl envs`)")
    s.add_argument("algo", metavar="ALGO", nargs="?", help=f"algorithm: {', '.join(sorted(ALGOS))}")
    s.add_argument("--seeds", type=int, default=None, help="number of seeds, trained vmapped in one process (default: 1)")
    s.add_argument("--seed", type=int, default=None, help="first seed (default: 0)")
    s.add_argument("--procs", type=int, default=None, metavar="P",
                   help="train the seeds in P processes side by side (P contiguous blocks, vmapped within each), "
                        "then merge them into one run directory (default: 1)")
    s.add_argument("--devices", type=int, default=None, metavar="D",
                   help="cut the seeds into D equal blocks trained side by side in this process, one per "
                        "device (on a CPU, D host devices: 2 keeps both cores of a 2-core machine busy; "
                        "default: 1, or the count of the run to resume)")
    s.add_argument("--episodes", type=int, default=None, help="training episodes (default: the preset's)")
    s.add_argument("--config", default=None, help="a preset YAML file (default: the paper's preset for ENV and ALGO)")
    s.add_argument("--set", nargs="*", metavar="FIELD=VALUE", help="override config fields, e.g. --set lr=1e-3")
    s.add_argument("--primitive", action="store_true", help="train on the primitive-action variant")
    s.add_argument("--out", default=None, help="run directory (default: runs/<env>-<algo>-<time>)")
    s.add_argument("--resume", metavar="RUN", default=None,
                   help="continue the killed or stopped run in RUN from its last checkpoint (its own config and seeds)")
    s.add_argument("--checkpoint-every", type=float, default=DEFAULT_CHECKPOINT_EVERY, metavar="SECONDS",
                   help=f"checkpoint the whole training state this often, between chunks, and at the end "
                        f"(default: {DEFAULT_CHECKPOINT_EVERY:.0f}; 0 = after every chunk)")
    s.add_argument("--log", action="append", choices=KINDS, default=None,
                   help="also log the metrics rows to TensorBoard or Weights & Biases (repeat for both)")
    s.add_argument("--quiet", action="store_true", help="no progress display")
    s.add_argument("--json", action="store_true", help="print the result as one JSON object")
    s.set_defaults(func=cmd_train)

    def job_args(s: argparse.ArgumentParser) -> None:
        s.add_argument("--ray", metavar="ADDRESS", default=None,
                       help="run the jobs as Ray tasks on the cluster at ADDRESS (host:port, auto, or local for a "
                            "Ray started here); needs pip install -e '.[ray]'")
        s.add_argument("--checkpoint-every", type=float, default=DEFAULT_CHECKPOINT_EVERY, metavar="SECONDS",
                       help=f"checkpoint each job this often (default: {DEFAULT_CHECKPOINT_EVERY:.0f})")
        s.add_argument("--devices", type=int, default=None, metavar="D",
                       help="cut each job's seeds into D equal blocks, one per device, as train --devices does "
                            "(default: 1, or the count a job's run was started with)")
        s.add_argument("--json", action="store_true", help="print the result as one JSON object")

    s = sub.add_parser("sweep", help="run a grid of training jobs (a sweep file), here or on a Ray cluster")
    s.add_argument("sweep", metavar="SWEEP.yaml", help="sweep file (see configs/sweeps/)")
    s.add_argument("--out", default=None, help="folder of all the run directories (default: runs/sweeps/<name>)")
    s.add_argument("--max-retries", type=int, default=3,
                   help="with --ray: run a job again this many times when its worker dies (default: 3)")
    s.add_argument("--list", action="store_true", help="list the jobs and their run directories, train nothing")
    job_args(s)
    s.set_defaults(func=cmd_sweep)

    s = sub.add_parser("reproduce", help="train every run of a figure of the paper, then draw it and tabulate it")
    s.add_argument("figure", metavar="FIGURE", help="fig7 ... fig13 (see `macmarl presets`), or a figure file")
    s.add_argument("--seeds", type=int, default=None, help="number of seeds (default: the figure's, 20)")
    s.add_argument("--episodes-scale", type=float, default=1.0, metavar="S",
                   help="train S times each panel's episode budget (default: 1)")
    s.add_argument("--out", default=None,
                   help="folder of the runs, figure and table (default: runs/FIGURE, or runs/FIGURE-<N>seeds-x<S>)")
    job_args(s)
    s.set_defaults(func=cmd_reproduce)

    s = sub.add_parser("info", help="what a run is: config, seeds, versions, state, progress, returns, "
                                    "seeds at 0.9 x the optimal return")
    s.add_argument("run", metavar="RUN", help="run directory written by `macmarl train`")
    s.add_argument("--reference", type=float, default=None, metavar="R",
                   help="return the bar is a fraction of (default: the env's optimal return)")
    s.add_argument("--json", action="store_true", help="print one JSON object")
    s.set_defaults(func=cmd_info)

    s = sub.add_parser("eval", help="evaluate the policies of a trained run")
    s.add_argument("run", metavar="RUN", help="run directory written by `macmarl train`")
    s.add_argument("--episodes", type=int, default=10, help="evaluation episodes per seed (default: 10)")
    s.add_argument("--params", choices=["final", "best"], default="final", help="which saved parameters")
    s.add_argument("--json", action="store_true", help="print one JSON object")
    s.set_defaults(func=cmd_eval)

    s = sub.add_parser("plot", help="draw the learning curves (mean ± s.e. over seeds) of runs, finished or not")
    s.add_argument("runs", metavar="RUN", nargs="+", help="run directories written by `macmarl train`")
    s.add_argument("--out", default="learning_curves.png", help="output PNG (default: learning_curves.png)")
    s.add_argument("--labels", nargs="*", default=None, help="one legend label per RUN (default: the algorithm)")
    s.add_argument("--smooth", type=int, default=10, help="moving average over this many evaluations (default: 10)")
    s.add_argument("--title", default=None, help="figure title (default: the environment)")
    s.set_defaults(func=cmd_plot)

    s = sub.add_parser("presets", help="list the shipped experiment presets and the paper's figures (configs/)")
    s.add_argument("--json", action="store_true", help="print one JSON object")
    s.set_defaults(func=cmd_presets)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    func: Callable[[argparse.Namespace], Any] = args.func
    from macmarl.interrupts import EXIT_CODES, TrainingStopped

    try:
        func(args)
    except TrainingStopped as stop:
        print(stop, file=sys.stderr)
        return EXIT_CODES.get(stop.signal_name, 130)
    except MacmarlError as err:
        print(f"macmarl {args.command}: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # e.g. `macmarl info RUN | head`: the reader has gone, say nothing more
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141
    return 0


if __name__ == "__main__":
    sys.exit(main())
