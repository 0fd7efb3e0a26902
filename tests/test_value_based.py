"""Value-based methods: conditional argmax, targets against a brute-force reference, replay
equals rollout, schedules. Runs on the small user env of ``toy_env`` so that it compiles fast."""

from __future__ import annotations

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from macmarl.algos.value_based import ValueConfig, epsilon, hysteresis, make_train, td_loss
from macmarl.collect import collect
from macmarl.envs.eager import EagerEnv
from macmarl.joint import conditional_argmax, joint_components, joint_index, joint_mask, split_joint
from macmarl.networks import NetSizes, RecurrentNet
from toy_env import Workers, random_episodes

GAMMA = 0.9


# ------------------------------------------------------------------ joint actions, argmax
@pytest.mark.parametrize("num_actions", [(3, 3), (2, 3, 2), (4, 1, 3)])
def test_joint_index_is_row_major_with_agent_one_most_significant(num_actions):
    comp = joint_components(num_actions)
    for j, row in enumerate(comp):
        assert int(joint_index(jnp.asarray(row), num_actions)) == j
        assert j == int(np.ravel_multi_index(tuple(row), num_actions))
    assert np.array_equal(np.asarray(split_joint(jnp.arange(len(comp)), num_actions)), comp)


@pytest.mark.parametrize("seed", range(40))
def test_conditional_argmax_matches_brute_force(seed):
    rng = np.random.default_rng(seed)
    num_actions = (2, 3, 2)
    n, a_max = len(num_actions), max(num_actions)
    q = rng.normal(size=int(np.prod(num_actions))).astype(np.float32)
    fixed = rng.random(n) < 0.5
    fixed_action = np.array([rng.integers(k) for k in num_actions])
    avail = np.zeros((n, a_max), bool)
    for i, k in enumerate(num_actions):
        avail[i, :k] = rng.random(k) < 0.7
        avail[i, rng.integers(k)] = True
    best, best_q = None, -np.inf
    allowed = set()
    for combo in itertools.product(*[range(k) for k in num_actions]):
        ok = all(combo[i] == fixed_action[i] if fixed[i] else avail[i, combo[i]] for i in range(n))
        j = int(np.ravel_multi_index(combo, num_actions))
        if ok:
            allowed.add(j)
            if q[j] > best_q:
                best, best_q = j, q[j]
    mask = np.asarray(joint_mask(jnp.asarray(fixed), jnp.asarray(fixed_action), jnp.asarray(avail), num_actions))
    assert set(np.flatnonzero(mask)) == allowed
    got = conditional_argmax(jnp.asarray(q), jnp.asarray(fixed), jnp.asarray(fixed_action), jnp.asarray(avail), num_actions)
    assert int(got) == best


# --------------------------------------------------------------------------- schedules
def test_epsilon_and_hysteresis_schedules_follow_the_spec():
    cfg = ValueConfig(start_train=500, eps_end=0.05, eps_decay_episodes=4000, init_h=0.2, end_h=0.4)
    assert float(epsilon(cfg, jnp.asarray(499))) == 1.0
    assert float(epsilon(cfg, jnp.asarray(500))) == pytest.approx(1.0)
    assert float(epsilon(cfg, jnp.asarray(2500))) == pytest.approx(1 + 0.5 * (0.05 - 1))
    assert float(epsilon(cfg, jnp.asarray(90_000))) == pytest.approx(0.05)
    assert float(hysteresis(cfg, jnp.asarray(2500))) == pytest.approx(0.3)
    assert float(hysteresis(cfg, jnp.asarray(90_000))) == pytest.approx(0.4)


def test_hysteresis_scales_only_negative_errors():
    q = jnp.array([1.0, 1.0, 1.0])
    y = jnp.array([3.0, -1.0, 5.0])
    mask = jnp.array([True, True, False])
    # δ = 2 (kept), δ = -2 (scaled by h=0.5 -> -1); the third step is masked out.
    assert float(td_loss(q, y, mask, 0.5)) == pytest.approx((4.0 + 1.0) / 2)


# ------------------------------------------------------------ brute-force reference
class Net:
    """Step-by-step application of one recurrent net, for the reference."""

    def __init__(self, sizes: NetSizes, out: int, params):
        self.net, self.params = RecurrentNet(sizes, out), params

    def advance(self, h, x):
        e = self.net.apply(self.params, jnp.asarray(x), method=RecurrentNet.encode)
        return np.asarray(self.net.apply(self.params, jnp.asarray(h), e, method=RecurrentNet.cell))

    def q(self, h):
        return np.asarray(self.net.apply(self.params, jnp.asarray(h), method=RecurrentNet.head))


def reference_dec(ep, i, online: Net, target: Net, best_fn=None):
    """Targets of agent i straight from the definitions: walk the episode, advance the GRUs at
    the agent's decision points, accumulate r^c and τ over each macro-action."""
    L = int(ep["valid"].sum())
    h = np.zeros(online.net.sizes.gru)
    ht = np.zeros(target.net.sizes.gru)
    out = {}
    start = 0
    for t in range(L):
        if t == 0 or ep["mac_done"][t - 1, i]:
            h, ht = online.advance(h, ep["obs"][t, i]), target.advance(ht, ep["obs"][t, i])
            start = t
        if ep["mac_done"][t, i]:
            rc = sum(GAMMA ** (u - start) * ep["reward"][u] for u in range(start, t + 1))
            tau = t - start + 1
            qn = online.q(online.advance(h, ep["next_obs"][t, i]))
            qn_t = target.q(target.advance(ht, ep["next_obs"][t, i]))
            a = best_fn(t) if best_fn else int(np.argmax(np.where(ep["avail_next"][t, i], qn, -np.inf)))
            y = rc + GAMMA**tau * (1 - ep["terminal"][t]) * qn_t[a]
            out[t] = (online.q(h)[ep["action"][t, i]], y)
    return out


def brute_conditional_argmax(q, mac_done, action, avail, num_actions):
    best, best_q = None, -np.inf
    for combo in itertools.product(*[range(k) for k in num_actions]):
        if all(combo[j] == action[j] if not mac_done[j] else avail[j, combo[j]] for j in range(len(num_actions))):
            j = int(np.ravel_multi_index(combo, num_actions))
            if q[j] > best_q:
                best, best_q = j, q[j]
    return best


def reference_cen(ep, online: Net, target: Net, num_actions):
    L = int(ep["valid"].sum())
    h = np.zeros(online.net.sizes.gru)
    ht = np.zeros(target.net.sizes.gru)
    out, best = {}, {}
    start = 0
    for t in range(L):
        joint_obs = ep["obs"][t].reshape(-1)
        if t == 0 or ep["mac_done"][t - 1].any():
            h, ht = online.advance(h, joint_obs), target.advance(ht, joint_obs)
            start = t
        if ep["mac_done"][t].any():
            rc = sum(GAMMA ** (u - start) * ep["reward"][u] for u in range(start, t + 1))
            tau = t - start + 1
            nxt = ep["next_obs"][t].reshape(-1)
            qn = online.q(online.advance(h, nxt))
            qn_t = target.q(target.advance(ht, nxt))
            a = brute_conditional_argmax(qn, ep["mac_done"][t], ep["action"][t], ep["avail_next"][t], num_actions)
            best[t] = a
            y = rc + GAMMA**tau * (1 - ep["terminal"][t]) * qn_t[a]
            out[t] = (online.q(h)[int(np.ravel_multi_index(tuple(ep["action"][t]), num_actions))], y)
    return out, best


ENV = Workers(horizon=12)


def _setup(algo: str, history_explore: bool = False):
    cfg = ValueConfig(algo=algo, gamma=GAMMA, dec_mlp=8, dec_gru=6, dec_head=8, cen_mlp=8, cen_gru=7, cen_head=8,
                      batch_size=4, buffer_size=16, start_train=0, history_explore=history_explore)
    vb = make_train(cfg, ENV)
    state = vb.init(jax.random.PRNGKey(3))
    # distinct target parameters, so that online and target cannot be confused
    other = vb.init(jax.random.PRNGKey(4))
    for name in ("dec", "cen"):
        if getattr(state, name) is not None:
            state = state.replace(**{name: getattr(state, name).replace(target=getattr(other, name).params)})
    return cfg, vb, state


@pytest.mark.parametrize("algo", ["mac-dec-q", "mac-cen-q", "mac-dec-ddrqn"])
def test_targets_equal_brute_force(algo):
    cfg, vb, state = _setup(algo)
    eps = collect(ENV, vb.behaviour_act(state, jnp.asarray(1.0)), vb.carry0, jax.random.PRNGKey(7), 3)
    terms = jax.tree.map(np.asarray, jax.jit(vb.loss_terms)(state, vb.episode_batch(eps)))
    dec_sizes = NetSizes(cfg.dec_mlp, cfg.dec_gru, cfg.dec_head)
    cen_sizes = NetSizes(cfg.cen_mlp, cfg.cen_gru, cfg.cen_head)
    checked = 0
    for e in range(3):
        ep = {k: np.asarray(getattr(eps, k))[e] for k in
              ("obs", "next_obs", "action", "mac_done", "reward", "terminal", "valid", "avail_next")}
        cen_best = {}
        if state.cen is not None:
            ref, cen_best = reference_cen(ep, Net(cen_sizes, 9, state.cen.params), Net(cen_sizes, 9, state.cen.target),
                                          ENV.num_actions)
            q, y, mask = (x[e] for x in terms["cen"])
            assert set(np.flatnonzero(mask)) == set(ref)
            for t, (q_ref, y_ref) in ref.items():
                np.testing.assert_allclose([q[t], y[t]], [q_ref, y_ref], rtol=1e-5, atol=1e-5)
                checked += 1
        if state.dec is not None:
            for i in range(ENV.num_agents):
                p = jax.tree.map(lambda x: x[i], state.dec.params)
                pt = jax.tree.map(lambda x: x[i], state.dec.target)
                best_fn = None
                if algo == "mac-dec-ddrqn":
                    best_fn = lambda t: int(np.unravel_index(cen_best[t], ENV.num_actions)[i])  # noqa: E731
                ref = reference_dec(ep, i, Net(dec_sizes, 3, p), Net(dec_sizes, 3, pt), best_fn)
                q, y, mask = (x[i, e] for x in terms["dec"])
                assert set(np.flatnonzero(mask)) == set(ref)
                for t, (q_ref, y_ref) in ref.items():
                    np.testing.assert_allclose([q[t], y[t]], [q_ref, y_ref], rtol=1e-5, atol=1e-5)
                    checked += 1
    assert checked > 10


@pytest.mark.parametrize("algo", ["mac-dec-q", "mac-cen-q", "mac-dec-ddrqn", "parallel-mac-dec-ddrqn"])
def test_replay_equals_rollout(algo):
    """Hidden states carried while acting step by step equal the training-time masked scan
    (for Parallel: the centralized net on the cen-env, the decentralized nets on the dec-env)."""
    cfg, vb, state = _setup(algo, history_explore=True)
    for second_env in ([False, True] if algo.startswith("parallel") else [False]):
        _check_replay(cfg, vb, state, vb.behaviour_act(state, jnp.asarray(0.3), second_env),
                      dec=algo != "mac-cen-q" and (second_env or not algo.startswith("parallel")),
                      cen=algo != "mac-dec-q" and not second_env)


def _check_replay(cfg, vb, state, act, dec: bool, cen: bool):
    from macmarl.networks import recurrent_scan
    from macmarl import trajectories

    act = jax.jit(act)
    eager = EagerEnv(ENV, seed=5)
    ts, carry, key = eager.reset(), vb.carry0, jax.random.PRNGKey(0)
    obs, nxt, done, carries = [], [], [], []
    while not ts.done:
        key, sub = jax.random.split(key)
        carry, actions = act(carry, jax.tree.map(jnp.asarray, ts), sub)
        carries.append(jax.tree.map(np.asarray, carry))
        obs.append(ts.obs)
        ts = eager.step(np.asarray(actions))
        nxt.append(ts.obs)
        done.append(ts.mac_done)
    obs, nxt, done = np.stack(obs), np.stack(nxt), np.stack(done)
    valid = np.ones(len(obs), bool)
    assert dec or cen
    if dec:
        net = RecurrentNet(NetSizes(cfg.dec_mlp, cfg.dec_gru, cfg.dec_head), 3)
        u = trajectories.update_mask(trajectories.decision_points(done), valid)
        for i in range(ENV.num_agents):
            p = jax.tree.map(lambda x: x[i], state.dec.params)
            _, _, hs = recurrent_scan(net, p, jnp.asarray(obs[:, i]), u[:, i], jnp.asarray(nxt[:, i]))
            np.testing.assert_allclose(np.asarray(hs), np.stack([c[0][i] for c in carries]), atol=1e-6)
    if cen:
        net = RecurrentNet(NetSizes(cfg.cen_mlp, cfg.cen_gru, cfg.cen_head), 9)
        u = trajectories.update_mask(trajectories.decision_points(done.any(-1)), valid)
        _, _, hs = recurrent_scan(net, state.cen.params, jnp.asarray(obs.reshape(len(obs), -1)), u,
                                  jnp.asarray(nxt.reshape(len(obs), -1)))
        np.testing.assert_allclose(np.asarray(hs), np.stack([c[1] for c in carries]), atol=1e-6)


@pytest.mark.parametrize("algo", ["mac-dec-q", "mac-cen-q", "mac-dec-ddrqn", "parallel-mac-dec-ddrqn"])
def test_update_runs_vmapped_over_seeds_and_learns_something(algo):
    cfg = ValueConfig(algo=algo, gamma=GAMMA, batch_size=8, buffer_size=200, trace_len=4, train_freq=2,
                      start_train=4, eps_decay_episodes=20, target_update_freq=20, dec_gru=8, cen_gru=8)
    vb = make_train(cfg, ENV)
    states = jax.vmap(vb.init)(jax.random.split(jax.random.PRNGKey(0), 2))
    states, metrics = jax.jit(jax.vmap(lambda s: vb.update(s, 30)))(states)
    assert np.all(np.asarray(states.episodes) == 30)
    assert np.all(np.asarray(states.updates) > 0)
    losses = np.asarray(metrics["loss_dec"] + metrics["loss_cen"])
    assert np.all(np.isfinite(losses))
    assert np.all(losses[:, -1] > 0)


@pytest.mark.parametrize("algo", ["mac-dec-q", "mac-cen-q", "parallel-mac-dec-ddrqn"])
def test_learning_on_the_cut_batch_equals_learning_on_the_full_horizon(algo):
    """``prefix_cuts`` with whole sampled episodes: the gradient iteration on the batches cut to
    the shortest length holding every episode of both batches and of every vmapped seed is the one
    on the whole padded horizon."""
    H = 40  # cuts at 16, 24 and 40
    parallel = algo.startswith("parallel")
    pair = lambda a, b: jax.tree.map(lambda *x: jnp.stack(x), a, b)  # noqa: E731
    results = {}
    for cuts in (1, 3):
        cfg = ValueConfig(algo=algo, gamma=GAMMA, dec_gru=6, cen_gru=7, batch_size=2, buffer_size=4,
                          sample_episodes=True, prefix_cuts=cuts)
        vb = make_train(cfg, Workers(horizon=H))
        batch = lambda seed, lengths: vb.episode_batch(random_episodes(seed, lengths, H))  # noqa: E731
        long = batch(6, [31, 4])
        # (seed 0's batch, its dec-env batch, seed 1's, its dec-env batch): the longest episode is
        # seed 1's 19 steps (cut 24), then 31 steps in seed 0's dec-env batch (Parallel) or batch
        cases = [(batch(1, [7, 12]), batch(4, [3, 9]), batch(2, [19, 5]), batch(5, [6, 2])),
                 (batch(1, [7, 12]), long, batch(2, [19, 5]), batch(5, [6, 2])) if parallel
                 else (long, None, batch(2, [19, 5]), None)]
        states = jax.vmap(vb.init)(jax.random.split(jax.random.PRNGKey(0), 2))
        learn = jax.jit(jax.vmap(lambda s, b, db: vb.learn(s.dec, s.cen, b, db, jnp.float32(0.3))))
        results[cuts] = []
        for b0, d0, b1, d1 in cases:
            d0, d1 = (d0, d1) if parallel else (b0, b1)
            results[cuts].append(learn(states, pair(b0, b1), pair(d0, d1)))
    for full, cut in zip(results[1], results[3]):
        for x, y in zip(jax.tree.leaves(full), jax.tree.leaves(cut)):
            np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=1e-5, atol=1e-6)


def test_paced_updates_add_up_to_one_per_train_freq_steps():
    """Pacing may defer gradient iterations, never drop or add any: after every training
    iteration, iterations run + iterations owed = env steps // train_freq (start_train = 0),
    and the debt stays below what one collection can make due."""
    cfg = ValueConfig(algo="mac-dec-q", gamma=GAMMA, batch_size=8, buffer_size=200, trace_len=4, train_freq=1,
                      start_train=0, eps_decay_episodes=20, dec_gru=8)
    vb = make_train(cfg, ENV)
    states = jax.vmap(vb.init)(jax.random.split(jax.random.PRNGKey(3), 3))
    step = jax.jit(jax.vmap(lambda s: vb.update(s, 5)[0]))
    owed_seen = 0
    for _ in range(16):
        states = step(states)
        steps, updates, debt = (np.asarray(x) for x in (states.env_steps, states.updates, states.debt))
        np.testing.assert_array_equal(updates + debt, steps // cfg.train_freq)
        assert np.all(debt >= 0) and np.all(debt <= ENV.horizon // cfg.train_freq + 1)
        owed_seen = max(owed_seen, int(debt.max()))
    assert owed_seen > 0  # the toy episodes vary in length, so some iterations were deferred
