"""Asynchronous macro-action actor-critic methods (spec §10.5–§10.8) in one ``make_train``.

* ``mac-iac``: independent actor and critic per agent, both on the agent's own history (§10.5);
* ``mac-cac``: one joint actor over joint macro-actions and one joint critic (§10.6);
* ``naive-mac-iacc``: decentralized actors, one shared centralized critic trained on joint
  terminations; each actor uses the *joint* advantage at its own terminations (§10.7);
* ``mac-iaicc``: decentralized actors, one centralized critic per agent, trained only where that
  agent's macro-action ends and read at the step where it began (§10.8).

Every critic is either history-based (a recurrent net on the agent's or the joint
macro-observations) or state-based (``critic_input="state"``: an MLP on the env state, what the
reference runs on Box Pushing as ``MacIAISC`` / ``NaiveMacIASC``). On a primitive-action env the
same code is the primitive baseline (IAC, CAC; §10.9).

**One shape for all four methods.** Every group of nets (the actors, the critics) is a stack of
``C`` members on a leading axis: ``N`` per-agent nets, or a single centralized net (``C = 1``).
A member is described by a :class:`Stream`, its view of a batch: inputs (own obs, joint obs or
state), GRU update mask (its own decision points ``new_i`` or the joint ones ``newJ``), loss mask,
macro rewards ``R``/discounts ``g`` and start indices ``b`` of the sequence it is trained on
(the agent's ``ℓ_i`` or the joint ``ℓJ``). The prediction at a loss step is always ``V[b[t]]``
(spec §3.2): for a net advanced on its own loss sequence ``V[b[t]] = V[t]``; for the Mac-IAICC
critic (GRU on ``newJ``, loss on ``ℓ_i``) it is the required gather; for a state critic it is
``V(s[b[t]])``.

One training iteration (spec §8.2): ε from the schedule, ``train_freq`` fresh episodes collected in
waves of ``n_envs`` parallel envs, one update (``c_train_iteration`` critic steps, then one actor
step; spec §10.x pseudocode), then the critic targets are copied whenever the episode counter is
a multiple of ``c_target_update_freq``. ``ref_collection`` switches to the reference runner's
batch instead (the last ``train_freq`` episodes to finish among auto-resetting envs, biased
towards short episodes; spec §12.11 lists it as a deliberate deviation, so it is off by default).
``ref_evaluation`` likewise evaluates as the reference runner does (spec §9: ``n_envs`` episodes
side by side, the mean of the first ``eval_episodes`` to finish), so curves compare with theirs.

``obs_last_action`` (spec §4, off in every script) appends a one-hot of each agent's last
finished macro-action to its observation; the experiment driver wraps the env for it
(:class:`macmarl.envs.wrappers.LastActionObs`), so this module sees ordinary observations.
Options the spec lists as unused by every script are left out: TD(λ), soft target updates and
the hysteretic critic/advantage.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Literal

import jax
import jax.numpy as jnp
import optax
from flax import struct

from macmarl import trajectories
from macmarl.algos.value_based import Learner, make_optimizer, take
from macmarl.batching import masked_while, on_live_prefix, prefix_lengths, select_tree
from macmarl.collect import Episode, collect, discounted_returns, empty_episode, mean_return, step_record
from macmarl.config import require
from macmarl.envs.core import MacroEnv, TimeStep
from macmarl.joint import joint_index, joint_mask, joint_size, split_joint
from macmarl.networks import (NetSizes, RecurrentNet, StateMLP, init_recurrent, init_stacked, recurrent_scan_batch,
                              recurrent_step)

Array = jax.Array
Inputs = Literal["own", "joint", "state"]
Sequence_ = Literal["agent", "joint"]

METHODS = ("mac-iac", "mac-cac", "naive-mac-iacc", "mac-iaicc")

# (actor inputs, actor sequence), (critic history inputs, critic sequence) of each method.
LAYOUT: dict[str, tuple[tuple[Inputs, Sequence_], tuple[Inputs, Sequence_]]] = {
    "mac-iac": (("own", "agent"), ("own", "agent")),
    "mac-cac": (("joint", "joint"), ("joint", "joint")),
    "naive-mac-iacc": (("own", "agent"), ("joint", "joint")),
    "mac-iaicc": (("own", "agent"), ("joint", "agent")),
}


@dataclass(frozen=True)
class ActorCriticConfig:
    """Hyperparameters of the actor-critic methods (names follow spec §11; ref names in comments)."""

    algo: Literal["mac-iac", "mac-cac", "naive-mac-iacc", "mac-iaicc"] = "mac-iaicc"
    env: str = "box-pushing-6x6"
    primitive: bool = False
    horizon: int | None = None  # None: the env's own horizon
    total_episodes: int = 40_000  # total_epi
    gamma: float = 0.98
    actor_lr: float = 3e-4  # a_lr
    critic_lr: float = 3e-3  # c_lr
    optimizer: Literal["adam", "rmsprop"] = "adam"
    clip_norm: float | None = None
    clip_value: float | None = None
    train_freq: int = 32  # episodes per update (on-policy batch)
    n_envs: int = 32  # parallel envs; train_freq / n_envs waves per update
    ref_collection: bool = False  # ref runner's batch: first train_freq episodes to finish (§8.2, §12.11)
    ref_evaluation: bool = False  # ref runner's evaluation: n_envs episodes, the first eval_episodes to finish (§9)
    c_train_iteration: int = 1  # critic steps per update
    c_target_update_freq: int = 128  # episodes; hard copy when the episode count is a multiple
    n_step_td: int = 0  # n_step_TD; 0 or 1 = one-step targets
    eps_start: float = 1.0
    eps_end: float = 0.01
    eps_stable_at: int = 4000  # episodes of linear ε decay
    entropy_coef: float = 0.0  # w_H
    critic_input: Literal["history", "state"] = "history"
    pg_weight: Literal["end", "start"] = "end"  # γ^t of the macro-action's end step (ref) or start step
    cac_conditional_logprob: bool = False  # Mac-CAC loss on the distribution given busy agents
    obs_last_action: bool = False  # append a one-hot of the last finished macro-action to each obs
    actor_mlp: int = 32
    actor_gru: int = 32
    actor_head: int = 32
    critic_mlp: int = 32
    critic_gru: int = 32
    critic_head: int = 32
    critic_mid: int = 32  # c_mid_layer_size of the state critic
    eval_freq: int = 100  # evaluate every eval_freq − eval_freq % train_freq episodes
    eval_episodes: int = 10
    prefix_cuts: int = 3  # learn on the batch cut to the shortest of H, H/2, H/4 holding every episode

    def validate(self) -> None:
        require(self.algo in METHODS, f"algo must be one of {list(METHODS)}, got {self.algo!r}")
        for name in ("total_episodes", "train_freq", "n_envs", "c_train_iteration", "c_target_update_freq",
                     "eps_stable_at", "eval_freq", "eval_episodes", "actor_mlp", "actor_gru", "actor_head",
                     "critic_mlp", "critic_gru", "critic_head", "critic_mid", "prefix_cuts"):
            require(getattr(self, name) >= 1, f"config field {name!r} must be at least 1, got {getattr(self, name)}")
        require(self.n_step_td >= 0, f"n_step_td must be >= 0 (0 or 1 = one-step), got {self.n_step_td}")
        require(0.0 < self.gamma <= 1.0, f"gamma must be in (0, 1], got {self.gamma}")
        for name in ("actor_lr", "critic_lr"):
            require(getattr(self, name) > 0, f"{name} must be positive, got {getattr(self, name)}")
        for name in ("eps_start", "eps_end"):
            require(0.0 <= getattr(self, name) <= 1.0, f"{name} must be in [0, 1], got {getattr(self, name)}")
        require(self.entropy_coef >= 0, f"entropy_coef must be >= 0, got {self.entropy_coef}")
        require(self.horizon is None or self.horizon >= 1, f"horizon must be at least 1, got {self.horizon}")
        require(self.ref_collection or self.train_freq % self.n_envs == 0,
                f"train_freq ({self.train_freq}) must be a multiple of n_envs ({self.n_envs}); "
                f"episodes are collected in waves of n_envs (or set ref_collection=true)")
        require(not self.ref_collection or self.n_envs <= self.train_freq,
                f"with ref_collection, n_envs ({self.n_envs}) must not exceed train_freq ({self.train_freq})")


@dataclass(frozen=True)
class _OptSpec:
    """The fields :func:`make_optimizer` reads, for one of the two learning rates."""

    lr: float
    optimizer: str
    clip_norm: float | None
    clip_value: float | None


# ------------------------------------------------------------------------------ train state
@struct.dataclass
class ACState:
    """Actors and critics (params stacked on a member axis: ``N`` agents or 1 centralized net)."""

    actor: Learner  # target unused (ref's actor targets are never used, spec §6)
    critic: Learner
    key: Array
    episodes: Array  # training episodes completed
    env_steps: Array  # env steps of the training episodes


@struct.dataclass
class Stream:
    """One group of nets' view of a batch: leading axis = member ``C``, then ``[B, T]``.

    ``x``/``x_next``: inputs before/after step t (``[C, B, T, in]``); ``update``: GRU update mask;
    ``loss``: loss mask ℓ; ``reward``/``discount``: R and g of the member's sequence; ``start``: b;
    ``action``: the member's executed action index (m_i, or idx(m⃗) for a joint member).
    """

    x: Array
    x_next: Array
    update: Array
    loss: Array
    reward: Array
    discount: Array
    start: Array
    action: Array


# ---------------------------------------------------------------------- pure building blocks
def epsilon(cfg: ActorCriticConfig, episodes: Array) -> Array:
    """ε = eps_start + min(E / eps_stable_at, 1)·(eps_end − eps_start), E = episodes done (§5)."""
    frac = jnp.minimum(episodes / cfg.eps_stable_at, 1.0)
    return cfg.eps_start + frac * (cfg.eps_end - cfg.eps_start)


def mixture_log_probs(logits: Array, eps: Array | float, real: Array) -> Array:
    """log π_ε = log((1 − ε)·softmax(logits) + ε/|out|) over the real actions (§5), in log space.

    ``real [..., out]`` marks the head's real actions (padding of heterogeneous agents is excluded
    from the softmax and from |out|); padding entries get −inf.
    """
    eps = jnp.asarray(eps, jnp.float32)
    logp = jax.nn.log_softmax(jnp.where(real, logits, -jnp.inf), axis=-1)
    logp = jnp.where(real, logp, 0.0)  # keeps −inf − (−inf) out of the gradient of padding entries
    uniform = jnp.log(eps) - jnp.log(jnp.sum(real, axis=-1, keepdims=True).astype(jnp.float32))
    return jnp.where(real, jnp.logaddexp(jnp.log1p(-eps) + logp, uniform), -jnp.inf)


def restrict(log_probs: Array, allowed: Array) -> Array:
    """Renormalise a log-distribution to the ``allowed`` entries (others −inf)."""
    masked = jnp.where(allowed, log_probs, -jnp.inf)
    return masked - jax.scipy.special.logsumexp(masked, axis=-1, keepdims=True)


def entropy(log_probs: Array, real: Array) -> Array:
    """Entropy of a log-distribution over its real, non-zero entries (NaN-safe for −inf entries)."""
    ok = real & (log_probs > -jnp.inf)
    safe = jnp.where(ok, log_probs, 0.0)
    return -jnp.sum(jnp.where(ok, jnp.exp(safe) * safe, 0.0), axis=-1)


def at_start(values: Array, start: Array) -> Array:
    """``values[..., b[t]]`` along the last (time) axis: the prediction at a loss step (§3.2)."""
    return jnp.take_along_axis(values, start, axis=-1)


def n_step_targets(s: Stream, term: Array, bootstrap: Array, n: int) -> Array:
    """Ĝ of §3.5 along each member's squeezed sequence of each episode, ``[C, B, T]``
    (0 off the loss steps); ``term [B, T]``, ``bootstrap [C, B, T]`` the target next-values."""
    fn = lambda r, g, tm, b, m: trajectories.n_step_returns(r, g, tm, b, m, n)  # noqa: E731
    per_member = jax.vmap(fn, in_axes=(0, 0, 0, 0, 0))  # over episodes
    return jax.vmap(per_member, in_axes=(0, 0, None, 0, 0))(s.reward, s.discount, term, bootstrap, s.loss)


def masked_mean(x: Array, mask: Array) -> Array:
    """Σ mask·x / Σ mask (0 when the mask is empty)."""
    mask = mask.astype(jnp.float32)
    return jnp.sum(mask * x) / jnp.maximum(jnp.sum(mask), 1.0)


def build_stream(ep: Episode, der: trajectories.Derived, inputs: Inputs, seq: Sequence_,
                 num_actions: tuple[int, ...]) -> Stream:
    """The :class:`Stream` of a group whose members read ``inputs`` (``own`` obs o_i, ``joint``
    obs o⃗, or the env ``state``) and train on the ``seq`` sequence (agent i's ℓ_i, R_i, g_i, b_i
    with m_i, or the joint ℓJ, RJ, gJ, bJ with idx(m⃗)). Own inputs advance the GRU on new_i,
    joint inputs on newJ (spec §3.1). ``ep`` and ``der`` are batched ``[B, T, ...]``."""
    B, T, N, O = ep.obs.shape
    members = N if "own" == inputs or seq == "agent" else 1
    agents = lambda x: jnp.moveaxis(x, -1, 0)  # noqa: E731  [B, T, N] -> [N, B, T]
    if inputs == "own":
        x, x_next, new = jnp.moveaxis(ep.obs, 2, 0), jnp.moveaxis(ep.next_obs, 2, 0), agents(der.new)
    elif inputs == "joint":
        x, x_next = ep.obs.reshape(1, B, T, N * O), ep.next_obs.reshape(1, B, T, N * O)
        new = der.new_joint[None]
    else:
        x, x_next, new = ep.state[None], ep.next_state[None], der.new_joint[None]
    if seq == "agent":
        loss, reward, discount, start = map(agents, (der.loss, der.reward, der.discount, der.start))
        action = agents(ep.action)
    else:
        loss, reward, discount, start = (y[None] for y in (der.loss_joint, der.reward_joint,
                                                          der.discount_joint, der.start_joint))
        action = joint_index(ep.action, num_actions)[None]
    valid = jnp.broadcast_to(der.valid, (members, B, T))
    new = jnp.broadcast_to(new, (members, B, T))
    update = jax.vmap(jax.vmap(trajectories.update_mask))(new, valid)
    wide = lambda y: jnp.broadcast_to(y, (members, *y.shape[1:]))  # noqa: E731
    return Stream(x=wide(x), x_next=wide(x_next), update=update, loss=wide(loss), reward=wide(reward),
                  discount=wide(discount), start=wide(start), action=wide(action))


def busy_at_decision(ep: Episode, der: trajectories.Derived) -> Array:
    """``[B, T, N]``: agents still running their macro-action at the joint decision point bJ[t]
    (new_j[bJ[t]] = 0); with ``ep.action[t]`` they define the actions Mac-CAC's acting policy
    could choose at that point (spec §5.1 acting rule)."""
    new_at_b = jnp.take_along_axis(der.new, der.start_joint[..., None], axis=1)
    return ~new_at_b


def _where(cond: Array, a: Any, b: Any) -> Any:
    """Per-env select between two pytrees whose leaves lead with the env axis."""
    return jax.tree.map(lambda x, y: jnp.where(cond.reshape((-1,) + (1,) * (x.ndim - 1)), x, y), a, b)


def collect_first_finished(env: MacroEnv, act: Callable, carry0: Any, key: Array, n_envs: int,
                           count: int) -> tuple[Episode, Array]:
    """The reference runner's batch (spec §8.2, §12.11), kept as an option: ``n_envs`` envs start
    together and each restarts as soon as its episode ends; stepping stops after the step at which
    ``count`` episodes have finished, and the batch is the last ``count`` episodes to finish (lower
    env index first within a step, like the runner's FIFO of ``count`` episodes; with more envs
    than ``count``, more than ``count`` can end on one step, and the highest-indexed win). Unfinished
    episodes are dropped, which biases the batch towards short episodes.

    Returns the records ``[count, H, ...]`` and the number of env steps simulated.
    """
    k_reset, key = jax.random.split(key)
    states, ts = jax.vmap(env.reset)(jax.random.split(k_reset, n_envs))
    fresh_carries = jax.tree.map(lambda x: jnp.broadcast_to(x, (n_envs, *jnp.shape(x))), carry0)
    template = empty_episode(env, jax.tree.map(lambda x: x[0], ts))
    empty = lambda lead: jax.tree.map(lambda x: jnp.zeros((lead, *x.shape), x.dtype), template)  # noqa: E731
    rows, H = jnp.arange(n_envs), env.horizon

    # Each env's buffer is not cleared when its episode ends: its steps past the new episode's
    # length keep stale records, and the batch is cut to each episode's length once at the end
    # (clearing every step cost a pass over all buffers per step).
    def body(c: tuple, active: Array) -> tuple:
        states, ts, carries, t, bufs, out, out_len, done, steps, key = c
        key2, k_act, k_step, k_reset = jax.random.split(key, 4)
        carries2, actions = jax.vmap(act)(carries, ts, jax.random.split(k_act, n_envs))
        states2, nts = jax.vmap(env.step)(jax.random.split(k_step, n_envs), states, actions)
        at = jnp.where(active, t, H)  # a finished (vmapped) collection writes nothing
        bufs = bufs.replace(**{k: getattr(bufs, k).at[rows, at].set(v, mode="drop")
                               for k, v in step_record(ts, nts).items()})
        finished = nts.done & active
        rank = jnp.cumsum(finished)  # 1-based order among this step's finishers
        kept = finished & (rank > jnp.sum(finished) - count)  # only the last `count` of them enter
        slot = jnp.where(kept, (done + rank - 1) % count, count)  # FIFO of `count`
        out = jax.tree.map(lambda o, b: o.at[slot].set(b, mode="drop"), out, bufs)
        out_len = out_len.at[slot].set(t + 1, mode="drop")
        fresh_states, fresh_ts = jax.vmap(env.reset)(jax.random.split(k_reset, n_envs))
        states2, ts2 = _where(finished, (fresh_states, fresh_ts), (states2, nts))
        carries2 = _where(finished, fresh_carries, carries2)
        new = (states2, ts2, carries2, jnp.where(finished, 0, t + 1), done + jnp.sum(finished, dtype=jnp.int32),
               steps + n_envs, key2)
        states, ts, carries, t, done, steps, key = select_tree(active, new, (states, ts, carries, t, done, steps, key))
        return states, ts, carries, t, bufs, out, out_len, done, steps, key

    zero = jnp.zeros((), jnp.int32)
    init = (states, ts, fresh_carries, jnp.zeros((n_envs,), jnp.int32), empty(n_envs), empty(count),
            jnp.zeros((count,), jnp.int32), zero, zero, key)
    final = masked_while(lambda c: c[7] < count, body, init)
    keep = jnp.arange(H)[None, :] < final[6][:, None]  # [count, H]: the steps of each kept episode
    out = jax.tree.map(lambda o: jnp.where(keep.reshape(keep.shape + (1,) * (o.ndim - 2)), o, 0), final[5])
    return out, final[8]


def evaluation_return(cfg: ActorCriticConfig, env: MacroEnv, act: Callable, carry0: Any, key: Array) -> Array:
    """One evaluation (spec §9): the mean discounted return of ``eval_episodes`` episodes of ``act``
    run to their ends, or with ``ref_evaluation`` the reference runner's: ``n_envs`` episodes start
    together, each env restarts when its episode ends, and the mean is over the first
    ``eval_episodes`` to finish (:func:`collect_first_finished`), which favours short episodes."""
    if not cfg.ref_evaluation:
        return mean_return(env, act, carry0, key, cfg.eval_episodes, cfg.gamma)
    ep, _ = collect_first_finished(env, act, carry0, key, cfg.n_envs, cfg.eval_episodes)
    return jnp.mean(discounted_returns(ep, cfg.gamma))


# ---------------------------------------------------------------------------------- builder
@dataclass(frozen=True)
class ActorCritic:
    """The compiled pieces of one actor-critic method for one env (see :func:`make_train`).

    Besides the driver contract (``init``, ``update``, ``evaluate``, ``greedy_act``, ``carry0``,
    ``iteration_episodes``) it exposes the acting-time and learning-time pieces the tests replay:
    ``policy_step``/``choose`` (one acting step of the actors), ``critic_step`` (one acting-time step
    of the critics), ``streams`` (a batch's actor and critic views), ``actor_logits`` and
    ``critic_values`` (the scanned, masked learning-time outputs).
    """

    cfg: ActorCriticConfig
    env: MacroEnv
    init: Callable[[Array], ACState]
    update: Callable[[ACState, int], tuple[ACState, dict]]
    evaluate: Callable[[ACState, Array], Array]
    greedy_act: Callable[[ACState], Callable]
    carry0: Any
    iteration_episodes: int
    make_act: Callable[[Any, Array], Callable]
    policy_step: Callable
    choose: Callable
    critic_step: Callable
    critic_carry0: Any
    streams: Callable
    actor_logits: Callable
    critic_values: Callable
    learn: Callable
    collect_round: Callable | None = None  # (actor params, ε, key) -> (batch, env steps)


def make_train(cfg: ActorCriticConfig, env: MacroEnv) -> ActorCritic:
    """Build ``init(key)``, ``update(state, k)`` (k training iterations, jittable, vmappable over
    seeds) and ``evaluate(state, key)`` for ``cfg.algo`` on ``env``."""
    N, O, A, S = env.num_agents, env.max_obs, env.max_actions, env.state_size
    num_actions = tuple(env.num_actions)
    J = joint_size(num_actions)
    (a_inputs, a_seq), (c_hist_inputs, c_seq) = LAYOUT[cfg.algo]
    c_inputs: Inputs = "state" if cfg.critic_input == "state" else c_hist_inputs
    joint_actor = a_inputs == "joint"
    n_actors = 1 if joint_actor else N
    n_critics = N if (c_seq == "agent" or c_inputs == "own") else 1
    in_size = {"own": O, "joint": N * O, "state": S}

    actor_net = RecurrentNet(NetSizes(cfg.actor_mlp, cfg.actor_gru, cfg.actor_head), J if joint_actor else A)
    critic_sizes = NetSizes(cfg.critic_mlp, cfg.critic_gru, cfg.critic_head)
    state_critic = c_inputs == "state"
    critic_net = StateMLP(critic_sizes, cfg.critic_mid) if state_critic else RecurrentNet(critic_sizes, 1)
    # Real entries of each actor's head, [n_actors, out].
    real = jnp.ones((1, J), bool) if joint_actor else env.action_padding_mask
    actor_tx = make_optimizer(_OptSpec(cfg.actor_lr, cfg.optimizer, cfg.clip_norm, cfg.clip_value))
    critic_tx = make_optimizer(_OptSpec(cfg.critic_lr, cfg.optimizer, cfg.clip_norm, cfg.clip_value))

    # ------------------------------------------------------------------------------ acting
    def acting_inputs(ts: TimeStep, inputs: Inputs, members: int) -> tuple[Array, Array]:
        """The members' inputs ``[C, in]`` and GRU update flags ``[C]`` at one acting step."""
        if inputs == "own":
            return ts.obs, ts.mac_done
        x = ts.obs.reshape(-1) if inputs == "joint" else ts.state
        return jnp.broadcast_to(x, (members, x.shape[0])), jnp.broadcast_to(jnp.any(ts.mac_done), (members,))

    def allowed(ts: TimeStep) -> Array:
        """``[n_actors, out]`` the actions each actor may pick now: available ones; for the joint
        actor, the joint actions that keep busy agents on their running macro-action."""
        if joint_actor:
            return joint_mask(~ts.mac_done, ts.cur_mac, ts.avail, num_actions)[None]
        return ts.avail & env.action_padding_mask

    def policy_step(params: Any, h: Array, ts: TimeStep, eps: Array) -> tuple[Array, Array, Array]:
        """One acting step of the actors: new hidden ``[n_actors, G]``, raw logits and the
        behaviour log-distribution (π_ε restricted to the allowed actions), ``[n_actors, out]``."""
        x, u = acting_inputs(ts, a_inputs, n_actors)
        h, logits = jax.vmap(lambda p, h, x, u: recurrent_step(actor_net, p, h, x, u))(params, h, x, u)
        return h, logits, restrict(mixture_log_probs(logits, eps, real), allowed(ts))

    def choose(log_probs: Array, key: Array) -> Array:
        """Sample each actor's action and return the per-agent actions ``[N]``."""
        picked = jax.random.categorical(key, log_probs, axis=-1).astype(jnp.int32)
        return split_joint(picked[0], num_actions) if joint_actor else picked

    def make_act(params: Any, eps: Array) -> Callable:
        """The policy ``act(h, ts, key) -> (h, actions)`` sampling from π_ε (ε = 0: from π)."""
        def act(h: Array, ts: TimeStep, key: Array) -> tuple[Array, Array]:
            h, _, log_probs = policy_step(params, h, ts, eps)
            return h, choose(log_probs, key)

        return act

    carry0 = jnp.zeros((n_actors, cfg.actor_gru))
    critic_carry0 = jnp.zeros((n_critics, cfg.critic_gru))

    def critic_step(params: Any, h: Array, ts: TimeStep) -> tuple[Array, Array]:
        """Acting-time step of the critics (not needed to act; replayed by the tests):
        new hidden ``[n_critics, G]`` and the current values ``[n_critics]``."""
        x, u = acting_inputs(ts, c_inputs, n_critics)
        if state_critic:
            return h, jax.vmap(lambda p, x: critic_net.apply(p, x)[0])(params, x)
        h, v = jax.vmap(lambda p, h, x, u: recurrent_step(critic_net, p, h, x, u))(params, h, x, u)
        return h, v[:, 0]

    def greedy_act(state: ACState) -> Callable:
        return make_act(state.actor.params, jnp.zeros(()))

    # ------------------------------------------------------------------------ learning nets
    def streams(ep: Episode) -> tuple[Stream, Stream, trajectories.Derived]:
        der = trajectories.derive_batch(ep.mac_done, ep.reward, ep.valid, ep.terminal, cfg.gamma)
        return (build_stream(ep, der, a_inputs, a_seq, num_actions),
                build_stream(ep, der, c_inputs, c_seq, num_actions), der)

    def member_scan(net: RecurrentNet, p: Any, x: Array, u: Array, xn: Array) -> tuple[Array, Array]:
        """Learning-time pass of one member over a batch ``[B, T, in]``: ``(y, y_next)``."""
        ys, yn, _ = recurrent_scan_batch(net, p, x, u, xn)
        return ys, yn

    def member_values(p: Any, x: Array, u: Array, xn: Array) -> tuple[Array, Array]:
        """One critic's per-step values V[t] and next values V'[t], ``[B, T]``."""
        if state_critic:
            return critic_net.apply(p, x)[..., 0], critic_net.apply(p, xn)[..., 0]
        ys, yn = member_scan(critic_net, p, x, u, xn)
        return ys[..., 0], yn[..., 0]

    def critic_values(params: Any, s: Stream) -> tuple[Array, Array]:
        """All critics' V[t] and V'[t], ``[n_critics, B, T]``."""
        return jax.vmap(member_values)(params, s.x, s.update, s.x_next)

    def actor_logits(params: Any, s: Stream) -> Array:
        """All actors' raw logits at every step, ``[n_actors, B, T, out]``."""
        return jax.vmap(lambda p, x, u, xn: member_scan(actor_net, p, x, u, xn)[0])(params, s.x, s.update, s.x_next)

    # ------------------------------------------------------------------------------ losses
    def critic_loss(p: Any, x: Array, u: Array, xn: Array, start: Array, loss: Array, target: Array) -> Array:
        """Σ ℓ (Ĝ − V[b[t]])² / Σ ℓ for one critic."""
        v, _ = member_values(p, x, u, xn)
        return masked_mean((target - at_start(v, start)) ** 2, loss)

    def actor_loss(p: Any, x: Array, u: Array, xn: Array, s_loss: Array, start: Array, action: Array,
                   adv: Array, real_a: Array, choice: Array, eps: Array) -> tuple[Array, Array]:
        """−Σ ℓ·γ^t·(log π_ε(m|h)·Â + w_H·H(π_ε)) / Σ ℓ for one actor, and its mean entropy."""
        logits, _ = member_scan(actor_net, p, x, u, xn)
        logp = mixture_log_probs(logits, eps, real_a)
        if cfg.cac_conditional_logprob and joint_actor:
            logp = restrict(logp, choice)
        ent = entropy(logp, real_a)
        t = jnp.arange(x.shape[1], dtype=jnp.float32)
        when = jnp.broadcast_to(t, start.shape) if cfg.pg_weight == "end" else start.astype(jnp.float32)
        weight = jnp.power(cfg.gamma, when)
        objective = take(logp, action) * jax.lax.stop_gradient(adv) + cfg.entropy_coef * ent
        return -masked_mean(weight * objective, s_loss), masked_mean(ent, s_loss)

    def step(tx: optax.GradientTransformation, loss_fn: Callable, learner: Learner, *data: Any,
             has_aux: bool = False) -> tuple[Learner, Array]:
        """One optimizer step of every member (vmapped over the member axis of params and data)."""
        def one(params, opt, *d):
            out, grads = jax.value_and_grad(loss_fn, has_aux=has_aux)(params, *d)
            upd, opt = tx.update(grads, opt, params)
            return optax.apply_updates(params, upd), opt, out

        params, opt, out = jax.vmap(one)(learner.params, learner.opt, *data)
        return learner.replace(params=params, opt=opt), out

    def learn(actor: Learner, critic: Learner, ep: Episode, eps: Array) -> tuple[Learner, Learner, dict]:
        """One update on a fresh batch (spec §10.x actor-critic pseudocode), on the batch cut to
        the shortest of ``prefix_cuts`` lengths that holds all its episodes (same result)."""
        lengths = prefix_lengths(ep.valid.shape[1], cfg.prefix_cuts)
        return on_live_prefix(lambda e: learn_on(actor, critic, e, eps), ep, ep.valid, lengths)

    def learn_on(actor: Learner, critic: Learner, ep: Episode, eps: Array) -> tuple[Learner, Learner, dict]:
        a_s, c_s, der = streams(ep)
        _, boot = critic_values(critic.target, c_s)
        targets = jax.lax.stop_gradient(n_step_targets(c_s, der.term, boot, cfg.n_step_td))
        c_data = (c_s.x, c_s.update, c_s.x_next, c_s.start, c_s.loss, targets)
        c_loss = jnp.zeros(n_critics)
        for i in range(cfg.c_train_iteration):
            critic, loss_i = step(critic_tx, critic_loss, critic, *c_data)
            c_loss = loss_i if i == 0 else c_loss
        values, _ = critic_values(critic.params, c_s)
        adv = targets - at_start(values, c_s.start)  # with the updated critic
        adv = jnp.broadcast_to(adv, (n_actors, *adv.shape[1:]))  # Naive: the joint Â for every actor
        B, T = der.valid.shape
        if joint_actor and cfg.cac_conditional_logprob:
            busy = busy_at_decision(ep, der)
            ones = jnp.ones((N, A), bool)
            choice = jax.vmap(jax.vmap(lambda f, m: joint_mask(f, m, ones, num_actions)))(busy, ep.action)[None]
        else:
            choice = jnp.ones((n_actors, B, T, real.shape[-1]), bool)
        actor, (a_loss, ent) = step(actor_tx, actor_loss, actor, a_s.x, a_s.update, a_s.x_next, a_s.loss,
                                    a_s.start, a_s.action, adv, jnp.broadcast_to(real[:, None, None], choice.shape),
                                    choice, jnp.broadcast_to(eps, (n_actors,)), has_aux=True)
        metrics = {"critic_loss": jnp.mean(c_loss), "actor_loss": jnp.mean(a_loss), "entropy": jnp.mean(ent),
                   "advantage": masked_mean(jnp.abs(adv), a_s.loss)}
        return actor, critic, metrics

    # ---------------------------------------------------------------------- init & update
    def init(key: Array) -> ACState:
        k_actor, k_critic, key = jax.random.split(key, 3)
        actor_params = init_stacked(lambda k: init_recurrent(actor_net, k, in_size[a_inputs]), k_actor, n_actors)
        if state_critic:
            one_critic = lambda k: critic_net.init(k, jnp.zeros(S))  # noqa: E731
        else:
            one_critic = lambda k: init_recurrent(critic_net, k, in_size[c_inputs])  # noqa: E731
        critic_params = init_stacked(one_critic, k_critic, n_critics)
        zero = jnp.zeros((), jnp.int32)
        return ACState(
            actor=Learner(params=actor_params, target=actor_params, opt=jax.vmap(actor_tx.init)(actor_params)),
            critic=Learner(params=critic_params, target=critic_params, opt=jax.vmap(critic_tx.init)(critic_params)),
            key=key, episodes=zero, env_steps=zero,
        )

    waves = cfg.train_freq // cfg.n_envs

    def collect_round(params: Any, eps: Array, key: Array) -> tuple[Episode, Array]:
        """``train_freq`` episodes for one update, records ``[train_freq, H, ...]``, and the env
        steps simulated: fresh episodes ``n_envs`` at a time (spec §8.2), or with
        ``ref_collection`` the reference runner's selection (:func:`collect_first_finished`)."""
        act = make_act(params, eps)
        if cfg.ref_collection:
            return collect_first_finished(env, act, carry0, key, cfg.n_envs, cfg.train_freq)
        if waves == 1:
            ep = collect(env, act, carry0, key, cfg.n_envs)
        else:
            eps_ = jax.lax.map(lambda k: collect(env, act, carry0, k, cfg.n_envs), jax.random.split(key, waves))
            ep = jax.tree.map(lambda x: x.reshape(cfg.train_freq, *x.shape[2:]), eps_)
        return ep, jnp.sum(ep.valid).astype(jnp.int32)

    def iteration(s: ACState, _: Any) -> tuple[ACState, dict]:
        key, k_col = jax.random.split(s.key)
        eps = epsilon(cfg, s.episodes)
        ep, steps = collect_round(s.actor.params, eps, k_col)
        actor, critic, metrics = learn(s.actor, s.critic, ep, eps)
        episodes = s.episodes + cfg.train_freq
        copy = episodes % cfg.c_target_update_freq == 0
        critic = critic.copy_target(copy)
        s = s.replace(actor=actor, critic=critic, key=key, episodes=episodes,
                      env_steps=s.env_steps + steps)
        metrics = {"train_return": jnp.mean(discounted_returns(ep, cfg.gamma)), "epsilon": eps, **metrics}
        return s, metrics

    def update(s: ACState, k: int) -> tuple[ACState, dict]:
        """``k`` training iterations; metrics are stacked ``[k]``."""
        return jax.lax.scan(iteration, s, None, length=k)

    def evaluate(s: ACState, key: Array) -> Array:
        """Mean discounted return of π's episodes (ε = 0; §9): ``eval_episodes`` run to their ends, or
        with ``ref_evaluation`` the reference runner's first to finish (:func:`evaluation_return`)."""
        return evaluation_return(cfg, env, greedy_act(s), carry0, key)

    return ActorCritic(
        cfg=cfg, env=env, init=init, update=update, evaluate=evaluate, greedy_act=greedy_act, carry0=carry0,
        iteration_episodes=cfg.train_freq, make_act=make_act, policy_step=policy_step, choose=choose,
        critic_step=critic_step, critic_carry0=critic_carry0, streams=streams, actor_logits=actor_logits,
        critic_values=critic_values, learn=learn, collect_round=collect_round,
    )


__all__ = [
    "ACState",
    "ActorCritic",
    "ActorCriticConfig",
    "LAYOUT",
    "METHODS",
    "Stream",
    "at_start",
    "build_stream",
    "busy_at_decision",
    "collect_first_finished",
    "entropy",
    "epsilon",
    "make_train",
    "masked_mean",
    "mixture_log_probs",
    "n_step_targets",
    "restrict",
]
