"""The ``macmarl`` command: a thin shell over the library."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any, Callable, Sequence

from macmarl.envs.core import MacroEnv, Policy
from macmarl.errors import MacmarlError


class CliError(MacmarlError):
    """A user error: printed as one line, exit status 2."""


def _make_env(name: str, primitive: bool = False) -> MacroEnv:
    from macmarl.envs import make

    return make(name, primitive=True) if primitive else make(name)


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
        "stderr": float(np.std(returns) / np.sqrt(len(returns))),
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


def cmd_render(args: argparse.Namespace) -> None:
    from macmarl.envs.render import episode_frames, save_gif

    env = _make_env(args.env, args.primitive)
    frames, ret = episode_frames(env, _policy(env, args.policy, args.seed), args.seed)
    path = save_gif(frames, args.out, fps=args.fps)
    print(f"wrote {path} ({len(frames)} frames, discounted return {ret:.4f})")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="macmarl",
        description="Asynchronous macro-action multi-agent RL: environments, training, evaluation.",
    )
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    s = sub.add_parser("envs", help="list the registered environments")
    s.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    s.set_defaults(func=cmd_envs)

    def env_args(s: argparse.ArgumentParser) -> None:
        s.add_argument("env", metavar="ENV", help="environment name (see `macmarl envs`)")
        s.add_argument("--policy", choices=["random", "optimal"], default="random",
                       help="uniform random actions, or the spec's scripted optimum (default: random)")
        s.add_argument("--primitive", action="store_true", help="use the primitive-action variant")
        s.add_argument("--seed", type=int, default=0, help="random seed (default: 0)")

    s = sub.add_parser("rollout", help="run a policy and report its discounted returns")
    env_args(s)
    s.add_argument("--episodes", type=int, default=100, help="number of episodes (default: 100)")
    s.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    s.set_defaults(func=cmd_rollout)

    s = sub.add_parser("render", help="draw one episode of a policy as a GIF")
    env_args(s)
    s.add_argument("--out", default="episode.gif", help="output GIF path (default: episode.gif)")
    s.add_argument("--fps", type=float, default=4.0, help="frames per second (default: 4)")
    s.set_defaults(func=cmd_render)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    func: Callable[[argparse.Namespace], Any] = args.func
    try:
        func(args)
    except MacmarlError as err:
        print(f"macmarl {args.command}: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
