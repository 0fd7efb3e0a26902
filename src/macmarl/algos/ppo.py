"""Macro-action PPO: ``mac-ippo`` and ``mac-mappo`` on the actor-critic streams.

* ``mac-ippo``: each agent's actor and a critic on the agent's own macro-observation history,
  both trained on the agent's own macro-action ends (the Mac-IAC streams);
* ``mac-mappo``: each agent's actor and an individual centralized critic per agent (joint
  history, or ``critic_input="state"``), advanced on joint decision points and trained only where
  that agent's macro-action ends (the Mac-IAICC streams).

Nets, acting, batch collection and the squeezed streams are those of
:mod:`macmarl.algos.actor_critic` (this module builds the matching actor-critic method and uses
its pieces); only the update differs. Per agent ``i`` with finished macro-actions
``k = 0 … K−1`` (end steps ``e_k`` = the loss steps ``ℓ_i``):

* ``V_k = V[b[e_k]]`` (the value at the step the macro-action began), ``V'_k = V'[e_k]`` (the
  value of the history after it ended), ``R_k`` its discounted reward and ``G_k = γ^τ_k``;
* ``δ_k = R_k + G_k·(1 − term_k)·V'_k − V_k`` and GAE ``A_k = δ_k + λ·G_k·(1 − term_k)·A_{k+1}``
  with ``A_K = 0``: a terminal end does not bootstrap; a time-limit end bootstraps from ``V'``
  (the macro-action still running at the time limit has no loss step and is dropped, as in
  every learner here); critic targets ``Ĝ_k = A_k + V_k``;
* for ``epochs`` passes over ``minibatches`` random splits of the batch's episodes (whole
  sequences, the nets are recurrent): the clipped surrogate
  ``−mean_ℓ min(ρ·Â, clip(ρ, 1 ± clip_eps)·Â) − w_H·mean_ℓ H(π)`` (H of the net's own π) with
  ``ρ = π_θ(m|h) / π_old(m|h)`` for each actor, and ``mean_ℓ (V[b] − Ĝ)²`` (optionally the
  clipped-value maximum) for each critic; each net steps its own optimizer (grad-norm clipping
  per agent's net). With ``target_kl``, the update ends early: the first minibatch on which
  ``mean_ℓ (ρ − 1) − log ρ`` (an estimate of KL(π_old ‖ π_θ) ≥ 0, averaged over the actors) exceeds
  it takes no step, nor does any after it (the metric ``update_steps`` counts the steps taken).

The behaviour policy is the ε-mixture of :func:`actor_critic.mixture_log_probs` (ε = 0 by
default: plain PPO); the ratio uses the same mixture, so old and new log-probabilities are of the
policy that acted.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Literal

import jax
import jax.numpy as jnp
import optax
from flax import struct

from macmarl import trajectories
from macmarl.algos import actor_critic as ac
from macmarl.algos.value_based import Learner, make_optimizer, take
from macmarl.batching import on_live_prefix, prefix_lengths
from macmarl.collect import Episode, collect, discounted_returns
from macmarl.config import require
from macmarl.envs.core import MacroEnv

Array = jax.Array

METHODS = ("mac-ippo", "mac-mappo")
STREAMS = {"mac-ippo": "mac-iac", "mac-mappo": "mac-iaicc"}  # the actor-critic method whose streams are used


@dataclass(frozen=True)
class PPOConfig:
    """Hyperparameters of macro-action PPO (defaults: MAPPO's usual values, Yu et al. 2022)."""

    algo: Literal["mac-ippo", "mac-mappo"] = "mac-mappo"
    env: str = "box-pushing-6x6"
    primitive: bool = False
    horizon: int | None = None  # None: the env's own horizon
    total_episodes: int = 40_000
    gamma: float = 0.98
    gae_lambda: float = 0.95  # λ of GAE over macro-action steps (1 = Monte Carlo, 0 = one-step TD)
    actor_lr: float = 5e-4
    critic_lr: float = 5e-4
    optimizer: Literal["adam", "rmsprop"] = "adam"
    clip_norm: float | None = 10.0  # max global grad norm of each agent's net (None: no clipping)
    clip_eps: float = 0.2  # ratio clip of the surrogate
    epochs: int = 5  # passes over the batch per update
    minibatches: int = 1  # episode minibatches per pass; must divide train_freq
    target_kl: float | None = None  # end the update at the first minibatch whose KL from π_old exceeds this (None: never)
    entropy_coef: float = 0.01  # w_H
    entropy_coef_end: float | None = None  # anneal w_H linearly to this over total_episodes (None: constant)
    normalize_advantages: bool = True  # Â ← (Â − mean)/std over every loss step of the batch
    value_clip: float | None = None  # clip V − V_old to ± this in the critic loss (None: plain MSE)
    value_norm: bool = False  # critics predict normalized values; running mean/std of the targets
    value_norm_beta: float = 0.99999  # decay of the running target statistics
    train_freq: int = 32  # episodes per update (the on-policy batch)
    n_envs: int = 32  # parallel envs; train_freq / n_envs waves per update
    ref_collection: bool = False  # reference runner's batch (actor_critic.collect_first_finished)
    ref_evaluation: bool = False  # reference runner's evaluation (actor_critic.evaluation_return)
    eps_start: float = 0.0  # ε-mixture exploration as in the actor-critic methods (0: none)
    eps_end: float = 0.0
    eps_stable_at: int = 4000
    critic_input: Literal["history", "state"] = "history"
    obs_last_action: bool = False  # append a one-hot of the last finished macro-action to each obs
    actor_mlp: int = 32
    actor_gru: int = 32
    actor_head: int = 32
    critic_mlp: int = 32
    critic_gru: int = 32
    critic_head: int = 32
    critic_mid: int = 32
    eval_freq: int = 100
    eval_episodes: int = 10
    prefix_cuts: int = 3  # update on the batch cut to the shortest of H, H/2, H/4 holding every episode

    def validate(self) -> None:
        require(self.algo in METHODS, f"algo must be one of {list(METHODS)}, got {self.algo!r}")
        for name in ("total_episodes", "train_freq", "n_envs", "epochs", "minibatches", "eps_stable_at",
                     "eval_freq", "eval_episodes", "actor_mlp", "actor_gru", "actor_head", "critic_mlp",
                     "critic_gru", "critic_head", "critic_mid", "prefix_cuts"):
            require(getattr(self, name) >= 1, f"config field {name!r} must be at least 1, got {getattr(self, name)}")
        require(0.0 < self.gamma <= 1.0, f"gamma must be in (0, 1], got {self.gamma}")
        require(0.0 <= self.gae_lambda <= 1.0, f"gae_lambda must be in [0, 1], got {self.gae_lambda}")
        require(self.clip_eps > 0, f"clip_eps must be positive, got {self.clip_eps}")
        require(0.0 < self.value_norm_beta < 1.0, f"value_norm_beta must be in (0, 1), got {self.value_norm_beta}")
        for name in ("actor_lr", "critic_lr"):
            require(getattr(self, name) > 0, f"{name} must be positive, got {getattr(self, name)}")
        for name in ("clip_norm", "value_clip", "target_kl"):
            v = getattr(self, name)
            require(v is None or v > 0, f"{name} must be positive or none, got {v}")
        for name in ("eps_start", "eps_end"):
            require(0.0 <= getattr(self, name) <= 1.0, f"{name} must be in [0, 1], got {getattr(self, name)}")
        require(self.entropy_coef >= 0, f"entropy_coef must be >= 0, got {self.entropy_coef}")
        require(self.entropy_coef_end is None or self.entropy_coef_end >= 0,
                f"entropy_coef_end must be >= 0 or none, got {self.entropy_coef_end}")
        require(self.horizon is None or self.horizon >= 1, f"horizon must be at least 1, got {self.horizon}")
        require(self.train_freq % self.minibatches == 0,
                f"minibatches ({self.minibatches}) must divide train_freq ({self.train_freq})")
        require(self.ref_collection or self.train_freq % self.n_envs == 0,
                f"train_freq ({self.train_freq}) must be a multiple of n_envs ({self.n_envs}); "
                f"episodes are collected in waves of n_envs (or set ref_collection=true)")
        require(not self.ref_collection or self.n_envs <= self.train_freq,
                f"with ref_collection, n_envs ({self.n_envs}) must not exceed train_freq ({self.train_freq})")

    def streams_config(self) -> ac.ActorCriticConfig:
        """The actor-critic config whose nets, acting and streams this method uses."""
        same = ("env", "primitive", "horizon", "total_episodes", "gamma", "optimizer", "train_freq", "n_envs",
                "ref_collection", "ref_evaluation", "eps_start", "eps_end", "eps_stable_at", "critic_input", "obs_last_action",
                "actor_mlp", "actor_gru", "actor_head", "critic_mlp", "critic_gru", "critic_head", "critic_mid",
                "eval_freq", "eval_episodes", "prefix_cuts")
        return ac.ActorCriticConfig(algo=STREAMS[self.algo], **{k: getattr(self, k) for k in same})


@dataclass(frozen=True)
class _OptSpec:
    lr: float
    optimizer: str
    clip_norm: float | None
    clip_value: None = None


# ------------------------------------------------------------------------------ train state
@struct.dataclass
class ValueNorm:
    """Running, debiased mean and mean square of each critic's targets, ``[n_critics]``."""

    mean: Array
    mean_sq: Array
    debias: Array

    def stats(self) -> tuple[Array, Array]:
        """Mean and standard deviation (``[n_critics]``)."""
        d = jnp.maximum(self.debias, 1e-5)
        mean, sq = self.mean / d, self.mean_sq / d
        return mean, jnp.sqrt(jnp.maximum(sq - mean**2, 1e-2))


@struct.dataclass
class PPOState:
    """Actors and critics stacked on a member axis (``target`` unused, kept equal to params)."""

    actor: Learner
    critic: Learner
    value_norm: ValueNorm
    key: Array
    episodes: Array
    env_steps: Array


# ---------------------------------------------------------------------- pure building blocks
def macro_gae(reward: Array, discount: Array, term: Array, value: Array, next_value: Array, mask: Array,
              lam: float) -> tuple[Array, Array]:
    """GAE(λ) along one squeezed sequence (``[T]`` per-step arrays, loss steps ``mask``).

    At loss step ``e_k``: ``reward`` = R_k, ``discount`` = G_k = γ^τ_k, ``value`` = V_k (the value
    at the macro-action's start), ``next_value`` = V'_k; ``term`` the env's terminal flag. Returns
    ``(advantage, return)`` ``[T]`` with A_k and A_k + V_k at the loss steps, 0 elsewhere.
    """
    mask = jnp.asarray(mask, bool)
    c = lambda x: trajectories.compact(jnp.asarray(x, jnp.float32), mask)  # noqa: E731
    r, g, cont, v, vn = c(reward), c(discount), c(1.0 - jnp.asarray(term, jnp.float32)), c(value), c(next_value)
    delta = r + g * cont * vn - v  # 0 beyond the K finished macro-actions (compact pads with 0)

    def back(after: Array, inp: tuple[Array, Array]) -> tuple[Array, Array]:
        d, coef = inp
        a = d + coef * after
        return a, a

    _, adv = jax.lax.scan(back, jnp.zeros((), jnp.float32), (delta, lam * g * cont), reverse=True)
    adv = trajectories.uncompact(adv, mask)
    return adv, jnp.where(mask, adv + jnp.asarray(value, jnp.float32), 0.0)


def clipped_surrogate(logp: Array, logp_old: Array, adv: Array, mask: Array, clip_eps: float) -> tuple[Array, Array]:
    """``−Σ ℓ·min(ρ·Â, clip(ρ, 1 − ε, 1 + ε)·Â) / Σ ℓ`` with ``ρ = exp(logp − logp_old)``, and the
    fraction of loss steps where the clip is active."""
    ratio = jnp.exp(logp - logp_old)
    unclipped = ratio * adv
    clipped = jnp.clip(ratio, 1.0 - clip_eps, 1.0 + clip_eps) * adv
    frac = ac.masked_mean((jnp.abs(ratio - 1.0) > clip_eps).astype(jnp.float32), mask)
    return -ac.masked_mean(jnp.minimum(unclipped, clipped), mask), frac


def value_loss(value: Array, value_old: Array, target: Array, mask: Array, clip: float | None) -> Array:
    """``Σ ℓ (V − Ĝ)² / Σ ℓ``; with ``clip``, the elementwise max with the clipped-value error
    ``(V_old + clip(V − V_old, ±clip) − Ĝ)²``."""
    err = (value - target) ** 2
    if clip is not None:
        err = jnp.maximum(err, (value_old + jnp.clip(value - value_old, -clip, clip) - target) ** 2)
    return ac.masked_mean(err, mask)


def normalize(x: Array, mask: Array) -> Array:
    """``(x − mean)/(std + 1e-8)`` over the masked entries (0 off the mask)."""
    mean = ac.masked_mean(x, mask)
    std = jnp.sqrt(ac.masked_mean((x - mean) ** 2, mask))
    return jnp.where(mask, (x - mean) / (std + 1e-8), 0.0)


# ---------------------------------------------------------------------------------- builder
@dataclass(frozen=True)
class PPO:
    """The compiled pieces of one PPO method for one env (driver contract plus test hooks).

    ``ac`` is the actor-critic method whose nets, acting step and streams are used;
    ``prepare(state, ep, eps)`` gives the batch's fixed quantities (old log-probs, old values,
    advantages, returns) that ``learn`` then optimizes for ``epochs`` passes.
    """

    cfg: PPOConfig
    env: MacroEnv
    ac: ac.ActorCritic
    init: Callable[[Array], PPOState]
    update: Callable[[PPOState, int], tuple[PPOState, dict]]
    evaluate: Callable[[PPOState, Array], Array]
    greedy_act: Callable[[PPOState], Callable]
    carry0: Any
    iteration_episodes: int
    prepare: Callable
    learn: Callable
    behaviour_log_probs: Callable
    values: Callable

    @property
    def make_act(self) -> Callable:
        """The acting policy, as on :class:`~macmarl.algos.actor_critic.ActorCritic`: the base's."""
        return self.ac.make_act


def make_train(cfg: PPOConfig, env: MacroEnv) -> PPO:
    """Build ``init(key)``, ``update(state, k)`` (k iterations, jittable, vmappable over seeds) and
    ``evaluate(state, key)`` for ``cfg.algo`` on ``env``."""
    base = ac.make_train(cfg.streams_config(), env)
    n_actors, n_critics = base.carry0.shape[0], base.critic_carry0.shape[0]
    real = env.action_padding_mask  # [N, A]: actors are per agent in both methods
    actor_tx = make_optimizer(_OptSpec(cfg.actor_lr, cfg.optimizer, cfg.clip_norm))
    critic_tx = make_optimizer(_OptSpec(cfg.critic_lr, cfg.optimizer, cfg.clip_norm))
    B, M = cfg.train_freq, cfg.minibatches

    def behaviour_log_probs(params: Any, s: ac.Stream, eps: Array) -> tuple[Array, Array]:
        """``log π_ε(m_i | h)`` of the executed action at every step and the entropy of π (the net's
        own distribution, not the ε-mixture: the bonus keeps π itself stochastic), ``[n_actors, B, T]``."""
        logits, mask = base.actor_logits(params, s), real[:, None, None]
        logp = ac.mixture_log_probs(logits, eps, mask)
        return take(logp, s.action), ac.entropy(ac.mixture_log_probs(logits, 0.0, mask), mask)

    def values(params: Any, s: ac.Stream, vn: ValueNorm) -> tuple[Array, Array]:
        """Denormalized predictions at the loss steps ``V[b[t]]`` and next values ``V'[t]``, ``[C, B, T]``."""
        v, vn_next = base.critic_values(params, s)
        mean, std = vn.stats() if cfg.value_norm else (jnp.zeros(n_critics), jnp.ones(n_critics))
        scale = lambda x: x * std[:, None, None] + mean[:, None, None]  # noqa: E731
        return scale(ac.at_start(v, s.start)), scale(vn_next)

    def prepare(state: PPOState, ep: Episode, eps: Array) -> dict:
        """Everything fixed during the epochs: streams, old log-probs, old values, Â and Ĝ."""
        a_s, c_s, der = base.streams(ep)
        logp_old, _ = behaviour_log_probs(state.actor.params, a_s, eps)
        v_old, v_next = values(state.critic.params, c_s, state.value_norm)
        gae = jax.vmap(jax.vmap(lambda r, g, tm, v, vn, m: macro_gae(r, g, tm, v, vn, m, cfg.gae_lambda),
                                in_axes=(0, 0, 0, 0, 0, 0)), in_axes=(0, 0, None, 0, 0, 0))
        adv, ret = gae(c_s.reward, c_s.discount, der.term, v_old, v_next, c_s.loss)
        adv = jnp.broadcast_to(adv, (n_actors, *adv.shape[1:]))
        if cfg.normalize_advantages:
            adv = normalize(adv, a_s.loss)
        return dict(a_s=a_s, c_s=c_s, logp_old=logp_old, v_old=v_old, adv=adv, ret=ret)

    def update_norm(vn: ValueNorm, ret: Array, mask: Array) -> ValueNorm:
        w = cfg.value_norm_beta
        m = jax.vmap(ac.masked_mean)(ret, mask)
        sq = jax.vmap(ac.masked_mean)(ret**2, mask)
        return ValueNorm(mean=w * vn.mean + (1 - w) * m, mean_sq=w * vn.mean_sq + (1 - w) * sq,
                         debias=w * vn.debias + (1 - w))

    def actor_objective(params: Any, d: dict, eps: Array, w_h: Array) -> tuple[Array, tuple]:
        """The actors' loss (clipped surrogate less the entropy bonus), with the means reported as
        metrics and the k3 estimate of the KL from the batch's policy that ``target_kl`` reads."""
        logp, ent = behaviour_log_probs(params, d["a_s"], eps)
        mask = d["a_s"].loss
        surr, frac = jax.vmap(lambda *x: clipped_surrogate(*x, cfg.clip_eps))(logp, d["logp_old"], d["adv"], mask)
        ent = jax.vmap(ac.masked_mean)(ent, mask)
        log_ratio = logp - d["logp_old"]
        kl = jax.vmap(ac.masked_mean)(-log_ratio, mask)
        kl_stop = jax.vmap(ac.masked_mean)(jnp.expm1(log_ratio) - log_ratio, mask)
        report = (jnp.mean(surr), jnp.mean(ent), jnp.mean(frac), jnp.mean(kl))
        return jnp.sum(surr - w_h * ent), (report, jnp.mean(kl_stop))

    def critic_objective(params: Any, d: dict, vn: ValueNorm) -> Array:
        c_s = d["c_s"]
        v, _ = base.critic_values(params, c_s)
        v = ac.at_start(v, c_s.start)
        ret, v_old = d["ret"], d["v_old"]
        if cfg.value_norm:  # the loss is on the normalized scale
            mean, std = vn.stats()
            to_norm = lambda x: (x - mean[:, None, None]) / std[:, None, None]  # noqa: E731
            ret, v_old = to_norm(ret), to_norm(v_old)
        per = jax.vmap(lambda *x: value_loss(*x, cfg.value_clip))(v, v_old, ret, c_s.loss)
        return jnp.sum(per)

    def step(tx: optax.GradientTransformation, learner: Learner, grads: Any) -> Learner:
        """One optimizer step of every member (grad-norm clipping per member)."""
        upd, opt = jax.vmap(tx.update)(grads, learner.opt, learner.params)
        params = optax.apply_updates(learner.params, upd)
        return learner.replace(params=params, target=params, opt=opt)

    def minibatch(d: dict, idx: Array) -> dict:
        """The episodes ``idx`` of every batched array (episode axis 1, after the member axis)."""
        return jax.tree.map(lambda x: jnp.take(x, idx, axis=1), d)

    def learn(state: PPOState, ep: Episode, eps: Array, w_h: Array, key: Array) -> tuple[PPOState, dict]:
        """One PPO update on a fresh batch: ``epochs`` × ``minibatches`` steps of each net, on the
        batch cut to the shortest of ``prefix_cuts`` lengths that holds all its episodes."""
        lengths = prefix_lengths(ep.valid.shape[1], cfg.prefix_cuts)
        return on_live_prefix(lambda e: learn_on(state, e, eps, w_h, key), ep, ep.valid, lengths)

    def learn_on(state: PPOState, ep: Episode, eps: Array, w_h: Array, key: Array) -> tuple[PPOState, dict]:
        d = prepare(state, ep, eps)
        vn = update_norm(state.value_norm, d["ret"], d["c_s"].loss) if cfg.value_norm else state.value_norm

        def one(carry: tuple, idx: Array) -> tuple[tuple, tuple]:
            actor, critic, stopped = carry
            mb = minibatch(d, idx)
            a_grads, (report, kl_estimate) = jax.grad(actor_objective, has_aux=True)(actor.params, mb, eps, w_h)
            c_loss, c_grads = jax.value_and_grad(critic_objective)(critic.params, mb, vn)
            stepped = (step(actor_tx, actor, a_grads), step(critic_tx, critic, c_grads))
            if cfg.target_kl is not None:
                stopped = stopped | (kl_estimate > cfg.target_kl)
                stepped = jax.tree.map(lambda old, new: jnp.where(stopped, old, new), (actor, critic), stepped)
            return (*stepped, stopped), (*report, c_loss / n_critics, ~stopped)

        perms = jax.vmap(lambda k: jax.random.permutation(k, B))(jax.random.split(key, cfg.epochs))
        (actor, critic, _), aux = jax.lax.scan(one, (state.actor, state.critic, jnp.zeros((), bool)),
                                               perms.reshape(cfg.epochs * M, B // M))
        surr, ent, frac, kl, c_loss, took = aux  # [epochs * minibatches] each
        metrics = {"actor_loss": surr[0], "entropy": ent[0], "clip_fraction": frac[-1], "approx_kl": kl[-1],
                   "critic_loss": c_loss[0], "advantage": ac.masked_mean(jnp.abs(d["adv"]), d["a_s"].loss),
                   "update_steps": jnp.sum(took).astype(jnp.float32)}
        return state.replace(actor=actor, critic=critic, value_norm=vn), metrics

    # ---------------------------------------------------------------------- init & update
    def init(key: Array) -> PPOState:
        k_net, key = jax.random.split(key)
        nets = base.init(k_net)
        learner = lambda p, tx: Learner(params=p, target=p, opt=jax.vmap(tx.init)(p))  # noqa: E731
        zero = jnp.zeros((), jnp.int32)
        zeros = jnp.zeros(n_critics)
        return PPOState(actor=learner(nets.actor.params, actor_tx), critic=learner(nets.critic.params, critic_tx),
                        value_norm=ValueNorm(mean=zeros, mean_sq=zeros, debias=zeros),
                        key=key, episodes=zero, env_steps=zero)

    waves = cfg.train_freq // cfg.n_envs

    def collect_round(params: Any, eps: Array, key: Array) -> tuple[Episode, Array]:
        """``train_freq`` episodes of π_ε and the env steps simulated (as in the actor-critic methods)."""
        act = base.make_act(params, eps)
        if cfg.ref_collection:
            return ac.collect_first_finished(env, act, base.carry0, key, cfg.n_envs, cfg.train_freq)
        if waves == 1:
            ep = collect(env, act, base.carry0, key, cfg.n_envs)
        else:
            eps_ = jax.lax.map(lambda k: collect(env, act, base.carry0, k, cfg.n_envs), jax.random.split(key, waves))
            ep = jax.tree.map(lambda x: x.reshape(cfg.train_freq, *x.shape[2:]), eps_)
        return ep, jnp.sum(ep.valid).astype(jnp.int32)

    def entropy_weight(episodes: Array) -> Array:
        if cfg.entropy_coef_end is None:
            return jnp.asarray(cfg.entropy_coef, jnp.float32)
        frac = jnp.minimum(episodes / cfg.total_episodes, 1.0)
        return cfg.entropy_coef + frac * (cfg.entropy_coef_end - cfg.entropy_coef)

    def iteration(s: PPOState, _: Any) -> tuple[PPOState, dict]:
        key, k_col, k_mb = jax.random.split(s.key, 3)
        eps = ac.epsilon(base.cfg, s.episodes)
        ep, steps = collect_round(s.actor.params, eps, k_col)
        s, metrics = learn(s, ep, eps, entropy_weight(s.episodes), k_mb)
        s = s.replace(key=key, episodes=s.episodes + cfg.train_freq, env_steps=s.env_steps + steps)
        return s, {"train_return": jnp.mean(discounted_returns(ep, cfg.gamma)), "epsilon": eps, **metrics}

    def update(s: PPOState, k: int) -> tuple[PPOState, dict]:
        """``k`` training iterations; metrics are stacked ``[k]``."""
        return jax.lax.scan(iteration, s, None, length=k)

    def greedy_act(s: PPOState) -> Callable:
        return base.make_act(s.actor.params, jnp.zeros(()))

    def evaluate(s: PPOState, key: Array) -> Array:
        """Mean discounted return of π's episodes (ε = 0), as the actor-critic methods evaluate
        (``ac.evaluation_return``: run to their ends, or the first to finish with ``ref_evaluation``)."""
        return ac.evaluation_return(base.cfg, env, greedy_act(s), base.carry0, key)

    return PPO(cfg=cfg, env=env, ac=base, init=init, update=update, evaluate=evaluate, greedy_act=greedy_act,
               carry0=base.carry0, iteration_episodes=cfg.train_freq, prepare=prepare, learn=learn,
               behaviour_log_probs=behaviour_log_probs, values=values)


__all__ = ["METHODS", "PPO", "PPOConfig", "PPOState", "ValueNorm", "clipped_surrogate", "macro_gae", "make_train",
           "normalize", "value_loss"]
