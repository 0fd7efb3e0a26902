"""Value-based macro-action methods (spec §10.1–§10.4) in one ``make_train``.

* ``mac-dec-q``: decentralized hysteretic Double-DRQN per agent on Mac-CERTs (§10.1);
* ``mac-cen-q``: one centralized Q over joint macro-actions with the conditional target (§10.2);
* ``mac-dec-ddrqn``: both nets on one buffer; the decentralized targets take their action from
  the conditional argmax of the freshly updated centralized net (§10.3);
* ``parallel-mac-dec-ddrqn``: the same learning rule with two envs and two buffers, one explored
  by the centralized policy and one by the decentralized policies (§10.4).

On a primitive-action env the same code is Dec-HDRQN / centralized primitive Q (§10.9).

One training iteration collects ``n_envs`` whole episodes, stores them, then runs the gradient
updates the reference loop (§8.1) would have run during those env steps: one every
``train_freq`` env steps once ``start_train`` episodes have been collected. Those updates are
paced (at most the running mean, rounded up, per iteration, the rest carried to the next ones) so that
seeds vmapped together do not all wait for the longest episode; the total count is the
reference's, less at most a few still owed at the end. Target nets are copied every
``target_update_freq`` env steps.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Literal

import jax
import jax.numpy as jnp
import optax
from flax import struct

from macmarl import buffers, trajectories
from macmarl.batching import on_live_prefix, prefix_lengths
from macmarl.collect import Episode, collect, discounted_returns, mean_return
from macmarl.config import require
from macmarl.envs.core import MacroEnv, TimeStep, random_actions
from macmarl.joint import conditional_argmax, joint_index, joint_size, split_joint
from macmarl.networks import NetSizes, RecurrentNet, init_recurrent, init_stacked, recurrent_scan_batch, recurrent_step

Array = jax.Array

METHODS = ("mac-dec-q", "mac-cen-q", "mac-dec-ddrqn", "parallel-mac-dec-ddrqn")


@dataclass(frozen=True)
class ValueConfig:
    """Hyperparameters of the value-based methods (names follow spec §11)."""

    algo: Literal["mac-dec-q", "mac-cen-q", "mac-dec-ddrqn", "parallel-mac-dec-ddrqn"] = "mac-dec-q"
    env: str = "box-pushing-8x8"
    primitive: bool = False
    horizon: int | None = None  # None: the env's own horizon
    total_episodes: int = 40_000
    n_envs: int = 1
    gamma: float = 0.98
    lr: float = 1e-3
    optimizer: Literal["adam", "rmsprop"] = "adam"
    clip_norm: float | None = None
    clip_value: float | None = None
    batch_size: int = 64
    train_freq: int = 10  # env steps between training events
    start_train: int = 500  # episodes collected before training starts
    buffer_size: int = 100_000  # trace windows, or episodes with sample_episodes
    sample_episodes: bool = False  # sample whole episodes instead of trace windows
    trace_len: int = 10
    target_update_freq: int = 5000  # env steps
    eps_end: float = 0.05
    eps_decay_episodes: int = 4000
    dynamic_h: bool = True
    init_h: float = 0.2
    end_h: float = 0.4
    h_stable_at: int | None = None  # None: eps_decay_episodes
    dec_mlp: int = 32
    dec_gru: int = 32
    dec_head: int = 32
    cen_mlp: int = 32
    cen_gru: int = 64
    cen_head: int = 32
    history_explore: bool = False  # False: exploration acts on Q(o) with a zero hidden state
    cen_explore: bool = True  # DDRQN: centralized exploration (False: Dec-Explore)
    explore_switch: bool = False  # DDRQN: mix centralized and decentralized exploration
    cen_explore_end: int | None = None  # DDRQN: episode after which exploration is decentralized
    eval_freq: int = 100  # training episodes between evaluations
    eval_episodes: int = 1
    prefix_cuts: int = 3  # with sample_episodes: learn on the batch cut to the shortest of H, H/2, H/4 holding every episode

    def validate(self) -> None:
        require(self.algo in METHODS, f"algo must be one of {list(METHODS)}, got {self.algo!r}")
        for name in ("total_episodes", "n_envs", "batch_size", "train_freq", "buffer_size",
                     "trace_len", "target_update_freq", "eps_decay_episodes", "eval_freq",
                     "eval_episodes", "dec_mlp", "dec_gru", "dec_head", "cen_mlp", "cen_gru", "cen_head", "prefix_cuts"):
            require(getattr(self, name) >= 1, f"config field {name!r} must be at least 1, got {getattr(self, name)}")
        require(self.start_train >= 0, f"start_train must be >= 0, got {self.start_train}")
        require(0.0 < self.gamma <= 1.0, f"gamma must be in (0, 1], got {self.gamma}")
        require(self.lr > 0, f"lr must be positive, got {self.lr}")
        require(0.0 <= self.eps_end <= 1.0, f"eps_end must be in [0, 1], got {self.eps_end}")
        for name in ("init_h", "end_h"):
            require(0.0 <= getattr(self, name) <= 1.0, f"{name} must be in [0, 1], got {getattr(self, name)}")
        require(self.horizon is None or self.horizon >= 1, f"horizon must be at least 1, got {self.horizon}")
        require(self.eval_freq % self.n_envs == 0,
                f"eval_freq ({self.eval_freq}) must be a multiple of n_envs ({self.n_envs})")
        require(self.batch_size <= self.buffer_size,
                f"batch_size ({self.batch_size}) cannot exceed buffer_size ({self.buffer_size})")

    @property
    def has_dec(self) -> bool:
        return self.algo != "mac-cen-q"

    @property
    def has_cen(self) -> bool:
        return self.algo != "mac-dec-q"


# ------------------------------------------------------------------------------ train state
@struct.dataclass
class Learner:
    """Online and target parameters of one net (or a stack of per-agent nets) and its optimizer."""

    params: Any
    target: Any
    opt: Any

    def copy_target(self, when: Array) -> "Learner":
        """Hard target update: the target becomes the online parameters where ``when`` holds."""
        return self.replace(target=jax.tree.map(lambda p, t: jnp.where(when, p, t), self.params, self.target))


@struct.dataclass
class ValueState:
    dec: Learner | None
    cen: Learner | None
    buffer: Any  # replay of the (only, or centralized-exploration) env
    dec_buffer: Any  # Parallel-MacDec-DDRQN: replay of the decentralized-exploration env
    key: Array
    env_steps: Array  # env steps taken by the (dec-side) env
    episodes: Array  # training episodes completed (dec side for Parallel)
    updates: Array  # gradient iterations done
    debt: Array  # gradient iterations due but not yet run (see ``iteration``)
    due_rate: Array  # running mean of the iterations falling due per training iteration
    loss: Array  # mean loss of the last training event (dec, cen)


# --------------------------------------------------------------------------- small pieces
def epsilon(cfg: ValueConfig, episodes: Array) -> Array:
    """ε = 1 until training starts, then linear to ``eps_end`` over ``eps_decay_episodes`` (§5)."""
    e = jnp.maximum(episodes - cfg.start_train, 0)
    frac = jnp.minimum(e / cfg.eps_decay_episodes, 1.0)
    eps = 1.0 + frac * (cfg.eps_end - 1.0)
    return jnp.where(episodes < cfg.start_train, 1.0, eps)


def hysteresis(cfg: ValueConfig, episodes: Array) -> Array:
    """Hysteresis factor h for negative TD errors (§6)."""
    if not cfg.dynamic_h:
        return 1.0 - epsilon(cfg, episodes)
    stable = cfg.h_stable_at or cfg.eps_decay_episodes
    e = jnp.maximum(episodes - cfg.start_train, 0)
    return jnp.minimum(cfg.end_h, cfg.init_h + (cfg.end_h - cfg.init_h) * e / stable)


def td_loss(q: Array, target: Array, mask: Array, h: Array | float) -> Array:
    """Masked hysteretic squared TD error, mean over loss steps: δ_h = δ if δ ≥ 0 else h·δ."""
    delta = jax.lax.stop_gradient(target) - q
    delta = jnp.where(delta >= 0, delta, h * delta)
    mask = mask.astype(jnp.float32)
    return jnp.sum(mask * delta**2) / jnp.maximum(jnp.sum(mask), 1.0)


def masked_argmax(q: Array, avail: Array) -> Array:
    return jnp.argmax(jnp.where(avail, q, -jnp.inf), axis=-1).astype(jnp.int32)


def take(q: Array, index: Array) -> Array:
    return jnp.take_along_axis(q, index[..., None], axis=-1)[..., 0]


def make_optimizer(cfg: Any) -> optax.GradientTransformation:
    """Adam (PyTorch defaults) or RMSprop, with optional clipping by value or norm."""
    parts = []
    if cfg.clip_value is not None:
        parts.append(optax.clip(cfg.clip_value))
    if cfg.clip_norm is not None:
        parts.append(optax.clip_by_global_norm(cfg.clip_norm))
    parts.append(optax.adam(cfg.lr, eps=1e-8) if cfg.optimizer == "adam" else optax.rmsprop(cfg.lr))
    return optax.chain(*parts)


# --------------------------------------------------------------------------------- builder
@dataclass(frozen=True)
class ValueBased:
    """The compiled pieces of one value-based method for one env (see :func:`make_train`)."""

    cfg: ValueConfig
    env: MacroEnv
    init: Callable[[Array], ValueState]
    update: Callable[[ValueState, int], tuple[ValueState, dict]]
    evaluate: Callable[[ValueState, Array], Array]
    greedy_act: Callable[[ValueState], Callable]
    carry0: Any  # the acting policy's initial carry (hidden states)
    iteration_episodes: int
    loss_terms: Callable[[ValueState, dict], dict]
    sample_batches: Callable[[ValueState, Array], tuple[dict, dict]]
    learn: Callable[..., tuple]  # (dec, cen, batch, dec_batch, h) -> (dec, cen, losses)
    episode_batch: Callable[[Episode], dict]
    behaviour_act: Callable[..., Callable]  # (state, eps, second_env=False) -> act


def make_train(cfg: ValueConfig, env: MacroEnv) -> ValueBased:
    """Build ``init(key)``, ``update(state, k)`` (k training iterations, jittable, vmappable
    over seeds) and ``evaluate(state, key)`` for ``cfg.algo`` on ``env``."""
    N, O, A = env.num_agents, env.max_obs, env.max_actions
    num_actions = env.num_actions
    J = joint_size(num_actions)
    dec_net = RecurrentNet(NetSizes(cfg.dec_mlp, cfg.dec_gru, cfg.dec_head), A)
    cen_net = RecurrentNet(NetSizes(cfg.cen_mlp, cfg.cen_gru, cfg.cen_head), J)
    tx = make_optimizer(cfg)
    parallel = cfg.algo == "parallel-mac-dec-ddrqn"

    # ---------------------------------------------------------------- acting
    def dec_q(params: Any, h: Array, obs: Array, u: Array) -> tuple[Array, Array]:
        return jax.vmap(lambda p, h, o, u: recurrent_step(dec_net, p, h, o, u))(params, h, obs, u)

    def cen_q(params: Any, h: Array, obs: Array, u: Array) -> tuple[Array, Array]:
        return recurrent_step(cen_net, params, h, obs.reshape(-1), u)

    def make_act(state: ValueState, eps: Array, mode: Literal["dec", "cen", "ddrqn"], greedy: bool):
        """Behaviour (or greedy) policy ``act(carry, ts, key)``; carry = (h_dec, h_cen)."""
        memoryless = not (greedy or cfg.history_explore)

        def act(carry: tuple[Array, Array], ts: TimeStep, key: Array) -> tuple[Any, Array]:
            h_dec, h_cen = carry
            free = ts.mac_done
            k_dec, k_cen, k_rand, k_mix = jax.random.split(key, 4)
            dec_actions = cen_actions = jnp.zeros(N, jnp.int32)
            if state.dec is not None and mode != "cen":
                h_dec, q = dec_q(state.dec.params, h_dec, ts.obs, free)
                if memoryless:
                    _, q = dec_q(state.dec.params, jnp.zeros_like(h_dec), ts.obs, jnp.ones(N, bool))
                explore = jax.random.uniform(k_dec, (N,)) < eps
                dec_actions = jnp.where(explore, random_actions(k_rand, ts.avail), masked_argmax(q, ts.avail))
            if state.cen is not None and mode != "dec":
                h_cen, qj = cen_q(state.cen.params, h_cen, ts.obs, jnp.any(free))
                if memoryless:
                    _, qj = cen_q(state.cen.params, jnp.zeros_like(h_cen), ts.obs, jnp.ones((), bool))
                best = split_joint(conditional_argmax(qj, ~free, ts.cur_mac, ts.avail, num_actions), num_actions)
                explore = jax.random.uniform(k_cen) < eps
                cen_actions = jnp.where(explore, random_actions(k_rand, ts.avail), best)
            if mode == "dec":
                actions = dec_actions
            elif mode == "cen":
                actions = cen_actions
            else:  # DDRQN behaviour: centralized, decentralized, or switching between them
                use_cen = jnp.asarray(cfg.cen_explore)
                if cfg.explore_switch:
                    use_cen = jax.random.uniform(k_mix) < eps
                if cfg.cen_explore_end is not None:
                    use_cen = use_cen & (state.episodes < cfg.cen_explore_end)
                actions = jnp.where(use_cen, cen_actions, dec_actions)
            return (h_dec, h_cen), actions

        return act

    carry0 = (jnp.zeros((N, cfg.dec_gru)), jnp.zeros(cfg.cen_gru))

    def behaviour_mode() -> tuple[str, str | None]:
        """(mode of the main env, mode of Parallel's second env)."""
        if cfg.algo == "mac-dec-q":
            return "dec", None
        if cfg.algo == "mac-cen-q":
            return "cen", None
        if parallel:
            return "cen", "dec"
        return "ddrqn", None

    eval_mode = "cen" if cfg.algo == "mac-cen-q" else "dec"

    def greedy_act(state: ValueState) -> Callable:
        return make_act(state, jnp.zeros(()), eval_mode, greedy=True)

    # ------------------------------------------------------------------ storage
    def to_record(ep: Episode) -> dict:
        """What the replay keeps of each step: the learner's inputs and the derived R/g/masks
        (computed here over the whole episode, so trace windows see full-macro values)."""
        der = trajectories.derive_batch(ep.mac_done, ep.reward, ep.valid, ep.terminal, cfg.gamma)
        fields = ("obs", "next_obs", "action", "mac_done", "avail_next")
        return {**{f: getattr(ep, f) for f in fields}, "der": der}

    def new_buffer(example: dict) -> Any:
        one = jax.tree.map(lambda x: x[0], example)
        trace = None if cfg.sample_episodes else cfg.trace_len
        return buffers.init(one, cfg.buffer_size, trace_len=trace)

    def add(buf: Any, ep: Episode) -> Any:
        return buffers.add(buf, to_record(ep), ep.valid)

    def sample(buf: Any, key: Array) -> dict:
        """A batch (whole episodes or trace windows) with loss masks restricted to the real,
        sampled steps and the GRU-update helpers ``valid``/``first``."""
        if cfg.sample_episodes:
            b = buffers.sample_episodes(buf, key, cfg.batch_size)
        else:
            b = buffers.sample_windows(buf, key, cfg.batch_size)
        der = b.data["der"]
        der = der.replace(loss=der.loss & b.valid[..., None], loss_joint=der.loss_joint & b.valid)
        return {**b.data, "der": der, "valid": b.valid, "first": b.first}

    # ------------------------------------------------------------------ losses
    def scan_batch(net: RecurrentNet, params: Any, xs: Array, us: Array, xn: Array) -> tuple[Array, Array]:
        ys, yn, _ = recurrent_scan_batch(net, params, xs, us, xn)
        return ys, yn

    def dec_inputs(batch: dict, i: int | Array) -> tuple[Array, Array, Array]:
        u = jax.vmap(trajectories.update_mask)(batch["der"].new[..., i], batch["valid"], batch["first"])
        return batch["obs"][:, :, i], u, batch["next_obs"][:, :, i]

    def cen_inputs(batch: dict) -> tuple[Array, Array, Array]:
        B, W = batch["valid"].shape
        u = jax.vmap(trajectories.update_mask)(batch["der"].new_joint, batch["valid"], batch["first"])
        return batch["obs"].reshape(B, W, -1), u, batch["next_obs"].reshape(B, W, -1)

    def cen_next_argmax(params: Any, batch: dict) -> Array:
        """Conditional argmax of the online centralized next-values at every step ``[B, W]``:
        agents still running after step t (d_j = 0) keep m_j[t] (§5.1 learning rule)."""
        _, qn = scan_batch(cen_net, params, *cen_inputs(batch))
        return batched_conditional_argmax(qn, batch)

    def batched_conditional_argmax(qn: Array, batch: dict) -> Array:
        cond = lambda q, d, m, av: conditional_argmax(q, ~d, m, av, num_actions)  # noqa: E731
        return jax.vmap(jax.vmap(cond))(qn, batch["mac_done"], batch["action"], batch["avail_next"])

    def cen_terms(params: Any, target: Any, batch: dict) -> tuple[Array, Array, Array]:
        """(Q of the executed joint action, conditional Double-Q target, ℓJ), each ``[B, W]``."""
        der = batch["der"]
        xs, us, xn = cen_inputs(batch)
        q, qn = scan_batch(cen_net, params, xs, us, xn)
        _, qn_target = scan_batch(cen_net, target, xs, us, xn)
        best = batched_conditional_argmax(jax.lax.stop_gradient(qn), batch)
        y = der.reward_joint + der.discount_joint * (1.0 - der.term) * take(qn_target, best)
        return take(q, joint_index(batch["action"], num_actions)), y, der.loss_joint

    def dec_terms(params: Any, target: Any, batch: dict, i: Array, best: Array | None) -> tuple[Array, Array, Array]:
        """(Q of agent i's executed macro-action, its target, ℓ_i), each ``[B, W]``. Without
        ``best`` the target is Double-Q on agent i's own net (Mac-Dec-Q); DDRQN passes the
        component of the centralized conditional argmax."""
        der = batch["der"]
        xs, us, xn = dec_inputs(batch, i)
        q, qn = scan_batch(dec_net, params, xs, us, xn)
        _, qn_target = scan_batch(dec_net, target, xs, us, xn)
        if best is None:  # Double-Q: the action from the online net, its value from the target
            best = masked_argmax(jax.lax.stop_gradient(qn), batch["avail_next"][:, :, i])
        y = der.reward[..., i] + der.discount[..., i] * (1.0 - der.term) * take(qn_target, best)
        return take(q, batch["action"][:, :, i]), y, der.loss[..., i]

    def cen_loss(params: Any, target: Any, batch: dict, h: Array | float) -> Array:
        return td_loss(*cen_terms(params, target, batch), h)

    def dec_loss_i(params: Any, target: Any, batch: dict, i: Array, best: Array | None, h: Array) -> Array:
        return td_loss(*dec_terms(params, target, batch, i, best), h)

    def loss_terms(s: ValueState, batch: dict) -> dict:
        """Every (prediction, target, loss mask) the method's losses use on ``batch``, with the
        current parameters: ``{"dec": [N, B, W] each, "cen": [B, W] each}`` (for inspection
        and tests)."""
        out = {}
        best = None
        if s.cen is not None:
            out["cen"] = cen_terms(s.cen.params, s.cen.target, batch)
            if cfg.algo != "mac-cen-q":
                best = split_joint(cen_next_argmax(s.cen.params, batch), num_actions)
        if s.dec is not None:
            out["dec"] = jax.vmap(lambda p, t, i, b: dec_terms(p, t, batch, i, b), in_axes=(0, 0, 0, None if best is None else 2))(
                s.dec.params, s.dec.target, jnp.arange(N), best)
        return out

    def episode_batch(ep: Episode) -> dict:
        """Whole episodes ``[B, H]`` as a training batch (what the replay would return)."""
        return {**to_record(ep), "valid": ep.valid, "first": ep.valid & (jnp.arange(ep.valid.shape[-1]) == 0)}

    def dec_step(learner: Learner, batch: dict, best: Array | None, h: Array) -> tuple[Learner, Array]:
        def one(params, target, opt, i, best_i):
            loss, grads = jax.value_and_grad(dec_loss_i)(params, target, batch, i, best_i, h)
            upd, opt = tx.update(grads, opt, params)
            return optax.apply_updates(params, upd), opt, loss

        best_axis = None if best is None else 2
        params, opt, loss = jax.vmap(one, in_axes=(0, 0, 0, 0, best_axis))(
            learner.params, learner.target, learner.opt, jnp.arange(N), best
        )
        return learner.replace(params=params, opt=opt), jnp.mean(loss)

    def cen_step(learner: Learner, batch: dict, h: Array | float) -> tuple[Learner, Array]:
        loss, grads = jax.value_and_grad(cen_loss)(learner.params, learner.target, batch, h)
        upd, opt = tx.update(grads, learner.opt, learner.params)
        return learner.replace(params=optax.apply_updates(learner.params, upd), opt=opt), loss

    def sample_batches(s: ValueState, key: Array) -> tuple[dict, dict]:
        """The batch of this gradient iteration, and Parallel's batch from the dec-env buffer."""
        k1, k2 = jax.random.split(key)
        batch = sample(s.buffer, k1)
        return batch, sample(s.dec_buffer, k2) if parallel else batch

    def learn_on(dec: Learner | None, cen: Learner | None, batch: dict, dec_batch: dict,
                 h: Array) -> tuple[Learner | None, Learner | None, Array]:
        """One gradient iteration of the method on sampled batches (spec §10.x pseudocode);
        returns the updated learners and their losses (dec, cen)."""
        loss_dec = loss_cen = jnp.zeros(())
        if cfg.algo == "mac-dec-q":
            dec, loss_dec = dec_step(dec, batch, None, h)
        elif cfg.algo == "mac-cen-q":
            cen, loss_cen = cen_step(cen, batch, h)
        else:
            cen, loss_cen = cen_step(cen, batch, 1.0)  # no hysteresis on the centralized loss
            best = split_joint(cen_next_argmax(cen.params, dec_batch), num_actions)  # [B, W, N]
            dec, loss_dec = dec_step(dec, dec_batch, best, h)
        return dec, cen, jnp.stack([loss_dec, loss_cen])

    def learn(dec: Learner | None, cen: Learner | None, batch: dict, dec_batch: dict,
              h: Array) -> tuple[Learner | None, Learner | None, Array]:
        """:func:`learn_on` the batches of whole episodes cut to the shortest of ``prefix_cuts``
        lengths that holds every sampled episode of both (same result). Trace windows are not cut:
        a batch of them nearly always holds a full one."""
        valid = batch["valid"] | dec_batch["valid"]
        lengths = prefix_lengths(valid.shape[1], cfg.prefix_cuts if cfg.sample_episodes else 1)
        return on_live_prefix(lambda b: learn_on(dec, cen, *b, h), (batch, dec_batch), valid, lengths)

    # --------------------------------------------------------------- init & update
    def init(key: Array) -> ValueState:
        k_dec, k_cen, k_buf, key = jax.random.split(key, 4)

        def learner(params: Any, stacked: bool) -> Learner:
            opt = jax.vmap(tx.init)(params) if stacked else tx.init(params)
            return Learner(params=params, target=params, opt=opt)

        dec = cen = None
        if cfg.has_dec:
            dec = learner(init_stacked(lambda k: init_recurrent(dec_net, k, O), k_dec, N), True)
        if cfg.has_cen:
            cen = learner(init_recurrent(cen_net, k_cen, N * O), False)
        shapes = jax.eval_shape(lambda k: to_record(collect(env, lambda c, ts, k: (c, ts.cur_mac), carry0, k, 1)), k_buf)
        example = jax.tree.map(lambda x: jnp.zeros(x.shape, x.dtype), shapes)
        buf = new_buffer(example)
        zero = jnp.zeros((), jnp.int32)
        return ValueState(dec=dec, cen=cen, buffer=buf, dec_buffer=new_buffer(example) if parallel else None,
                          key=key, env_steps=zero, episodes=zero, updates=zero, debt=zero,
                          due_rate=jnp.asarray(env.horizon * cfg.n_envs / cfg.train_freq, jnp.float32),
                          loss=jnp.zeros(2))

    main_mode, second_mode = behaviour_mode()
    max_run = env.horizon * cfg.n_envs // cfg.train_freq + 1  # most iterations one collection makes due

    def iteration(s: ValueState, _: Any) -> tuple[ValueState, dict]:
        key, k_col, k_col2, k_train = jax.random.split(s.key, 4)
        eps = epsilon(cfg, s.episodes)
        ep = collect(env, make_act(s, eps, main_mode, greedy=False), carry0, k_col, cfg.n_envs)
        buf = add(s.buffer, ep)
        dec_buf, counted = s.dec_buffer, ep
        if parallel:
            counted = collect(env, make_act(s, eps, second_mode, greedy=False), carry0, k_col2, cfg.n_envs)
            dec_buf = add(dec_buf, counted)
        steps = jnp.sum(counted.valid).astype(jnp.int32)
        env_steps = s.env_steps + steps
        episodes = s.episodes + cfg.n_envs
        due = env_steps // cfg.train_freq - s.env_steps // cfg.train_freq
        due = jnp.where(episodes >= cfg.start_train, due, 0)
        # Pacing: the due iterations join a debt, paid at most ceil(mean due) per training
        # iteration. Under vmap over seeds the update loop runs as often as the busiest seed needs;
        # paying every seed's due count at once would make all seeds wait for the longest episode.
        due_rate = jnp.where(due > 0, 0.9 * s.due_rate + 0.1 * due, s.due_rate)
        debt = s.debt + due
        run = jnp.minimum(debt, jnp.minimum(jnp.ceil(due_rate).astype(jnp.int32), max_run))
        h = hysteresis(cfg, episodes)
        s = s.replace(buffer=buf, dec_buffer=dec_buf, key=key, env_steps=env_steps, episodes=episodes,
                      debt=debt - run, due_rate=due_rate)

        # The batches are drawn before the loop (as many as the most updates one iteration can
        # run), which keeps the replay out of the loop: measured 1.5x faster per training
        # iteration at 1 seed than sampling inside the loop body (Box Pushing 8x8, Mac-Dec-Q).
        batches = jax.vmap(lambda k: sample_batches(s, k))(jax.random.split(k_train, max_run))

        def body(c: tuple) -> tuple:
            dec, cen, loss, i = c
            dec, cen, loss = learn(dec, cen, *jax.tree.map(lambda x: x[i], batches), h)
            return dec, cen, loss, i + 1

        init = (s.dec, s.cen, s.loss, jnp.zeros((), jnp.int32))
        dec, cen, loss, done_updates = jax.lax.while_loop(lambda c: c[3] < run, body, init)
        s = s.replace(dec=dec, cen=cen, loss=loss, updates=s.updates + done_updates)
        copy = env_steps // cfg.target_update_freq > (env_steps - steps) // cfg.target_update_freq
        s = s.replace(dec=None if s.dec is None else s.dec.copy_target(copy),
                      cen=None if s.cen is None else s.cen.copy_target(copy))
        metrics = {
            "train_return": jnp.mean(discounted_returns(counted, cfg.gamma)),
            "epsilon": eps,
            "loss_dec": s.loss[0],
            "loss_cen": s.loss[1],
        }
        return s, metrics

    def update(s: ValueState, k: int) -> tuple[ValueState, dict]:
        """``k`` training iterations; metrics are stacked ``[k]``."""
        return jax.lax.scan(iteration, s, None, length=k)

    def evaluate(s: ValueState, key: Array) -> Array:
        """Mean discounted return of ``eval_episodes`` greedy episodes (§9)."""
        return mean_return(env, greedy_act(s), carry0, key, cfg.eval_episodes, cfg.gamma)

    return ValueBased(cfg=cfg, env=env, init=init, update=update, evaluate=evaluate,
                      greedy_act=greedy_act, carry0=carry0, iteration_episodes=cfg.n_envs,
                      loss_terms=loss_terms, episode_batch=episode_batch,
                      sample_batches=sample_batches, learn=learn,
                      behaviour_act=lambda s, eps, second_env=False: make_act(
                          s, eps, second_mode if second_env else main_mode, greedy=False))

