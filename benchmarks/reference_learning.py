"""Parity of learning with the authors' PyTorch code: their learners on their Box Pushing env,
over many seeds, with exactly the hyperparameters of our preset for the same cell.

The reference code is not part of this project and is not installed with it. Set it up once in a
separate virtual environment (their code needs gym 0.22 and PyTorch; nothing of it enters this
repository):

    python -m venv /tmp/refvenv && . /tmp/refvenv/bin/activate
    pip install torch==2.13.0 gym==0.22.0 numpy six ipython pygame matplotlib
    git clone https://github.com/yuchen-x/MacroMARL /tmp/ref/MacroMARL
    git clone https://github.com/WeihaoTan/gym-macro-overcooked /tmp/ref/gym-macro-overcooked
    pip install --no-deps -e /tmp/ref/MacroMARL -e /tmp/ref/gym-macro-overcooked

Then, from this project's environment (it only launches their script as subprocesses):

    python benchmarks/reference_learning.py --cell 6x6:mac-iaicc --seeds 20 --procs 2 \\
        --python /tmp/refvenv/bin/python --macromarl /tmp/ref/MacroMARL --out runs/reference

Their command line is built from our resolved preset (``resolve_config``, ``--set`` overrides
apply to both sides), so a cell means the same hyperparameters here and there. Their seeds
start at 1 (``--seed 0`` leaves a run unseeded). Every evaluation their learner prints becomes a
row of ``metrics.csv`` in a run directory shaped like ours (``config.yaml`` names the
implementation), so ``macmarl plot OURS THEIRS`` compares the two; ``result.json`` holds the
same summary as ``benchmarks/learn_actor_critic.py`` writes for our runs (final return per
seed, seeds at the bar, first episode at the bar, last-10 counts). Run the same command again
after a kill: the seeds that finished are read back (``seedN/done.json``), the others start over.
``--report`` prints the summary of the seeds finished so far, from another shell while a run goes on
(it needs neither their clone nor their venv).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import re
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from macmarl.config import parse_overrides, to_dict
from macmarl.experiment import make_env, resolve_config
from macmarl.plots import standard_error
from macmarl.runs import atomic_write, write_metrics

sys.path.insert(0, str(Path(__file__).parent))
from learn_actor_critic import bar_history  # noqa: E402

# Cell label -> (env, algo) of our preset.
CELLS = {
    "6x6:mac-iaicc": ("box-pushing-6x6", "mac-iaicc"),
    "10x10:mac-iaicc": ("box-pushing-10x10", "mac-iaicc"),
    "14x14:mac-iaicc": ("box-pushing-14x14", "mac-iaicc"),
    "6x6:mac-cac": ("box-pushing-6x6", "mac-cac"),
    "8x8:mac-cac": ("box-pushing-8x8", "mac-cac"),
    "8x8:mac-dec-ddrqn": ("box-pushing-8x8", "mac-dec-ddrqn"),
    "8x8:mac-dec-q": ("box-pushing-8x8", "mac-dec-q"),
    "8x8:mac-cen-q": ("box-pushing-8x8", "mac-cen-q"),
}
# Their evaluation lines: actor-critic and value-based learners print differently.
PG_EVAL = re.compile(r"Finished: (\d+)/\d+ Evaluate learned policies with averaged returns (\S+) ")
VB_EVAL = re.compile(r"finish ([\d.]+) episodes .* latest return \((\S+)\)")


def _grid(cfg: Any) -> list[str]:
    env = make_env(cfg)
    return ["--env_id=BP-MA-v0", "--n_agent=2", f"--env_terminate_step={env.horizon}",
            "--big_box_reward=300", "--grid_dim", str(env.n), str(env.n)]


def pg_flags(cfg: Any) -> list[str]:
    """``pg_based_main.py`` arguments for an actor-critic config."""
    state = cfg.critic_input == "state"
    alg = {"mac-iac": "MacIAC", "mac-cac": "MacCAC", "naive-mac-iacc": "NaiveMacIASC" if state else "NaiveMacIACC",
           "mac-iaicc": "MacIAISC" if state else "MacIAICC"}[cfg.algo]
    if cfg.pg_weight != "end" or cfg.cac_conditional_logprob or cfg.clip_value or cfg.optimizer != "adam":
        raise SystemExit(f"{cfg.algo}: the config departs from the reference (pg_weight, cac_conditional_logprob, "
                         "clip_value or optimizer); the reference cannot run it")
    flags = [f"--alg={alg}", *_grid(cfg), f"--a_lr={cfg.actor_lr}", f"--c_lr={cfg.critic_lr}",
             f"--train_freq={cfg.train_freq}", f"--n_env={cfg.n_envs}", f"--c_train_iteration={cfg.c_train_iteration}",
             f"--c_target_update_freq={cfg.c_target_update_freq}", f"--n_step_TD={cfg.n_step_td}",
             f"--grad_clip_norm={cfg.clip_norm or 0}", f"--eps_start={cfg.eps_start}", f"--eps_end={cfg.eps_end}",
             f"--eps_stable_at={cfg.eps_stable_at}", f"--etrpy_w_start={cfg.entropy_coef}",
             f"--etrpy_w_end={cfg.entropy_coef}", f"--total_epi={cfg.total_episodes}", f"--gamma={cfg.gamma}",
             "--a_mlp_layer_size", str(cfg.actor_mlp), str(cfg.actor_head), f"--a_rnn_layer_size={cfg.actor_gru}",
             "--c_mlp_layer_size", str(cfg.critic_mlp), str(cfg.critic_head), f"--c_rnn_layer_size={cfg.critic_gru}",
             f"--c_mid_layer_size={cfg.critic_mid}", f"--eval_freq={cfg.eval_freq}",
             f"--eval_num_epi={cfg.eval_episodes}", "--eval_policy", "--sample_epi"]
    return flags + (["--obs_last_action"] if cfg.obs_last_action else [])


def vb_flags(cfg: Any) -> list[str]:
    """``value_based_main.py`` arguments for a value-based config."""
    alg = {"mac-dec-q": "MacDecQ", "mac-cen-q": "MacCenQ", "mac-dec-ddrqn": "MacDecDDRQN"}.get(cfg.algo)
    if alg is None or cfg.explore_switch or cfg.cen_explore_end is not None:
        raise SystemExit(f"{cfg.algo}: no reference script runs this config")
    flags = [f"--alg={alg}", *_grid(cfg), f"--n_env={cfg.n_envs}", f"--batch_size={cfg.batch_size}",
             f"--train_freq={cfg.train_freq}", f"--total_epi={cfg.total_episodes}",
             f"--replay_buffer_size={cfg.buffer_size}", f"--trace_len={cfg.trace_len}", f"--l_rate={cfg.lr}",
             f"--h_stable_at={cfg.h_stable_at or cfg.eps_decay_episodes}",
             f"--eps_l_d_steps={cfg.eps_decay_episodes}", "--eps_l_d", f"--eps_end={cfg.eps_end}",
             f"--discount={cfg.gamma}", f"--start_train={cfg.start_train}",
             f"--target_update_freq={cfg.target_update_freq}", f"--init_h={cfg.init_h}", f"--end_h={cfg.end_h}",
             f"--eval_freq={cfg.eval_freq}"]
    if cfg.algo == "mac-dec-ddrqn":
        flags += ["--dec_mlp_layer_size", str(cfg.dec_mlp), str(cfg.dec_head), f"--dec_rnn_h_size={cfg.dec_gru}",
                  "--cen_mlp_layer_size", str(cfg.cen_mlp), str(cfg.cen_head), f"--cen_rnn_h_size={cfg.cen_gru}"]
    else:
        side = ("cen_mlp", "cen_head", "cen_gru") if cfg.algo == "mac-cen-q" else ("dec_mlp", "dec_head", "dec_gru")
        mlp, head, gru = (getattr(cfg, f) for f in side)
        flags += ["--mlp_layer_size", str(mlp), str(head), f"--rnn_h_size={gru}"]
    switches = {"--dynamic_h": cfg.dynamic_h, "--sample_epi": cfg.sample_episodes,
                "--h_explore": cfg.history_explore, "--cen_explore": cfg.cen_explore and cfg.algo == "mac-dec-ddrqn"}
    return flags + [flag for flag, on in switches.items() if on]


def read_done(done: Path) -> tuple[list[tuple[int, float]], float]:
    """A finished seed's evaluations (episode, return) and wall seconds, from its ``done.json``."""
    doc = json.loads(done.read_text())
    return [(int(e), float(r)) for e, r in doc["evaluations"]], float(doc["wall_s"])


def run_seed(python: str, script: Path, flags: list[str], seed: int, work: Path,
             env: dict[str, str]) -> tuple[list[tuple[int, float]], float]:
    """Run one reference seed in its own folder with the process environment ``env``; return its
    evaluations and wall seconds. A seed that finished before (its ``done.json``) is read back, not
    run again; an unfinished one starts over (their learner cannot resume)."""
    done = work / "done.json"
    if done.is_file():
        return read_done(done)
    work.mkdir(parents=True, exist_ok=True)
    log = work / "log.txt"
    cmd = [python, str(script), *flags, f"--seed={seed}", f"--run_id={seed}", "--save_dir=run"]
    (work / "command.txt").write_text(" ".join(cmd) + "\n")
    pattern = PG_EVAL if script.name.startswith("pg") else VB_EVAL
    t0 = time.perf_counter()
    with open(log, "w") as out:
        code = subprocess.run(cmd, cwd=work, stdout=out, stderr=subprocess.STDOUT,
                              env=env).returncode
    wall = time.perf_counter() - t0
    evals = [(int(float(m.group(1))), float(m.group(2))) for m in map(pattern.search, log.read_text().splitlines()) if m]
    if code != 0 or not evals:
        raise SystemExit(f"reference seed {seed} failed (exit {code}, {len(evals)} evaluations); see {log}")
    atomic_write(done, json.dumps({"evaluations": evals, "wall_s": round(wall, 1)}))
    return evals, wall


def metric_rows(seeds: list[int], results: list[tuple[list[tuple[int, float]], float]]) -> list[dict]:
    return [{"seed": s, "episodes": e, "eval_return": r, "wall_s": round(w, 1)}
            for s, (evals, w) in zip(seeds, results) for e, r in evals]


def summarize(run: str, doc: dict, episodes: int, seeds: list[int],
              results: list[tuple[list[tuple[int, float]], float]], optimal: float, bar: float,
              wall_s: float | None) -> dict:
    """The summary of ``result.json`` (as ``learn_actor_critic.py`` writes for our runs) over ``seeds``;
    ``wall_s`` is None for a report of finished seeds while the run goes on."""
    final = np.array([evals[-1][1] for evals, _ in results])
    return {"run": run, "implementation": doc["implementation"]["name"], "episodes": episodes,
            "seeds": seeds, "optimal": round(optimal, 3), "final_eval_return": [round(float(x), 3) for x in final],
            "mean": round(float(final.mean()), 3),
            "se": round(float(standard_error(final)), 3),
            "bar": f">= {bar} x optimal", "seeds_meeting_bar": int(np.sum(final >= bar * optimal)),
            "wall_s_per_seed": [round(w, 1) for _, w in results],
            "wall_s": None if wall_s is None else round(wall_s, 1),
            **bar_history(metric_rows(seeds, results), seeds, optimal, bar)}


def same_settings(old: Any, doc: dict, cfg: Any) -> bool:
    """Whether a run directory's ``config.yaml`` (``old``) holds the settings of ``doc``: the same
    seeds and config, where a field the older file lacks (added to the library since) counts as
    its default."""
    if not isinstance(old, dict) or old.get("seeds") != doc["seeds"] or not isinstance(old.get("config"), dict):
        return False
    defaults = {f.name: f.default for f in dataclasses.fields(cfg)}
    return set(old["config"]) <= set(doc["config"]) and all(
        old["config"].get(k, defaults.get(k)) == v for k, v in doc["config"].items())


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--cell", required=True, choices=sorted(CELLS))
    p.add_argument("--seeds", type=int, default=20)
    p.add_argument("--first-seed", type=int, default=1, help="their seed 0 means unseeded, so seeds start at 1")
    p.add_argument("--procs", type=int, default=2, help="reference seeds run at once (one process each)")
    p.add_argument("--threads", type=int, default=1,
                   help="CPU threads of each reference process (OMP_NUM_THREADS, MKL_NUM_THREADS); PyTorch's default "
                        "takes every core, and two such processes on two cores ran 4x slower each than one alone")
    p.add_argument("--set", nargs="*", default=[], metavar="FIELD=VALUE", help="overrides of our preset, both sides")
    p.add_argument("--python", default="/tmp/refvenv/bin/python", help="python of the venv holding their code")
    p.add_argument("--macromarl", type=Path, default=Path("/tmp/ref/MacroMARL"), help="their repository")
    p.add_argument("--bar", type=float, default=0.9, help="fraction of the optimal return that counts as solved")
    p.add_argument("--out", type=Path, default=Path("runs/reference"))
    p.add_argument("--report", action="store_true",
                   help="print the summary of the seeds that finished so far (while a run goes on); run nothing")
    args = p.parse_args()
    if args.threads < 1:
        raise SystemExit("--threads must be >= 1")
    if args.first_seed < 1:
        raise SystemExit("--first-seed must be >= 1: the reference treats seed 0 as 'unseeded'")

    env_name, algo = CELLS[args.cell]
    cfg = resolve_config(env_name, algo, overrides=parse_overrides(args.set))
    value_based = algo.startswith(("mac-dec-q", "mac-cen-q", "mac-dec-ddrqn"))
    script = args.macromarl / "scripts" / ("value_based_main.py" if value_based else "pg_based_main.py")
    if not script.is_file() and not args.report:
        raise SystemExit(f"{script} not found: pass --macromarl with a clone of yuchen-x/MacroMARL")
    flags = vb_flags(cfg) if value_based else pg_flags(cfg)
    tag = "".join(f"+{k}={v}" for k, v in parse_overrides(args.set).items())
    run_dir = args.out / (args.cell.replace(":", "-") + tag + f"+seeds{args.first_seed}-{args.first_seed + args.seeds - 1}")
    seeds = list(range(args.first_seed, args.first_seed + args.seeds))
    doc = {"config": to_dict(cfg), "seeds": seeds,
           "implementation": {"name": "reference (yuchen-x/MacroMARL, PyTorch)", "script": script.name,
                              "flags": flags, "python": args.python}}
    text = yaml.safe_dump(doc, sort_keys=False)
    if (run_dir / "config.yaml").exists():  # the settings must match; where their code and venv live need not
        old = yaml.safe_load((run_dir / "config.yaml").read_text())
        if not same_settings(old, doc, cfg):
            raise SystemExit(f"{run_dir} holds a reference run of other settings; delete it or choose another --out")
    optimal = make_env(cfg).optimal_return
    if args.report:
        seeds = [s for s in seeds if (run_dir / f"seed{s}" / "done.json").is_file()]
        if not seeds:
            raise SystemExit(f"no seed of {run_dir} has finished yet (no seedN/done.json)")
        results = [read_done(run_dir / f"seed{s}" / "done.json") for s in seeds]
        print(json.dumps(summarize(run_dir.name, doc, cfg.total_episodes, seeds, results, optimal, args.bar, None)))
        return
    atomic_write(run_dir / "config.yaml", text)  # the same settings again: finished seeds are read back

    env = {**os.environ, "PYTHONUNBUFFERED": "1", "OMP_NUM_THREADS": str(args.threads), "MKL_NUM_THREADS": str(args.threads)}
    t0 = time.perf_counter()
    with ThreadPoolExecutor(args.procs) as pool:
        results = list(pool.map(lambda s: run_seed(args.python, script, flags, s, run_dir / f"seed{s}", env), seeds))
    write_metrics(run_dir, metric_rows(seeds, results))
    summary = summarize(run_dir.name, doc, cfg.total_episodes, seeds, results, optimal, args.bar,
                        time.perf_counter() - t0)
    atomic_write(run_dir / "result.json", json.dumps(summary, indent=2))
    print(json.dumps(summary), flush=True)


if __name__ == "__main__":
    main()
