"""Macro-action PPO (``mac-ippo``, ``mac-mappo``) against pure-Python references.

* GAE(λ) over each agent's macro-action steps vs a loop written from the definition, on random
  squeezed episodes (γ^τ discounts, terminal vs time-limit ends, busy-agent and padding steps);
* the clipped surrogate, its gradient and the clipped value loss vs hand computations;
* replay equals rollout: the old log-probabilities and values of an update equal what the
  acting-time nets gave while the episodes were collected, and its advantages are the reference
  GAE of those acting-time values (toy asynchronous env, both methods, history and state critics);
* updates under ``jit(vmap)`` over seeds with every option on, and a short learning check.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import macmarl.envs.box_pushing  # noqa: F401  (registers box-pushing-*)
from macmarl import experiment, trajectories
from macmarl.algos import actor_critic as ac
from macmarl.algos import ppo
from macmarl.collect import run_episode
from macmarl.config import ConfigError
from macmarl.envs import make
from toy_env import Workers, random_episodes

CHEAP = {"xla_backend_optimization_level": 0, "xla_llvm_disable_expensive_passes": True}


def run_cheap(fn, *args):
    """``jax.jit(fn)(*args)`` compiled with cheap LLVM settings (these graphs run for milliseconds)."""
    return jax.jit(fn).lower(*args).compile(CHEAP)(*args)


# ------------------------------------------------------------------ pure-Python reference
def ref_gae(done: list[int], reward: list[float], valid: list[int], term: list[int], value: list[float],
            next_value: list[float], gamma: float, lam: float) -> dict[int, tuple[float, float]]:
    """{end step e_k: (A_k, A_k + V_k)} of one agent's finished macro-actions, from the definition:
    δ_k = R_k + γ^τ_k·(1 − term)·V'[e_k] − V[b_k], A_k = δ_k + λ·γ^τ_k·(1 − term)·A_{k+1}, A_K = 0."""
    segs, start = [], 0
    for t in range(len(done)):
        if not valid[t]:
            break
        if done[t]:
            ret = sum(gamma ** (u - start) * reward[u] for u in range(start, t + 1))
            segs.append((t, start, ret, gamma ** (t - start + 1)))
            start = t + 1
    out, after = {}, 0.0
    for end, begin, ret, disc in reversed(segs):
        cont = 1.0 - term[end]
        adv = ret + disc * cont * next_value[end] - value[begin] + lam * disc * cont * after
        out[end] = (adv, adv + value[begin])
        after = adv
    return out


def random_episode(rng: np.random.Generator, T: int, N: int) -> dict:
    """Random asynchronous ends, a valid prefix, and a terminal or time-limit end."""
    length = int(rng.integers(2, T + 1))
    done = (rng.random((T, N)) < 0.35).astype(int)
    terminal = bool(rng.random() < 0.5)
    if terminal:
        done[length - 1, rng.integers(0, N)] = 1
    valid = [1] * length + [0] * (T - length)
    term = [0] * T
    term[length - 1] = int(terminal)
    reward = [float(rng.integers(-3, 5)) if v else 0.0 for v in valid]
    return dict(done=done, valid=valid, term=term, reward=reward)


gae_jit = jax.jit(jax.vmap(ppo.macro_gae, in_axes=(1, 1, None, 1, 1, 1, None)), static_argnums=6)


@pytest.mark.parametrize("lam", [0.0, 0.7, 1.0])
def test_macro_gae_matches_reference_on_random_squeezed_episodes(lam):
    gamma, T, N = 0.9, 12, 3
    rng = np.random.default_rng(int(lam * 10))
    checked_terminal = checked_limit = 0
    for _ in range(40):
        e = random_episode(rng, T, N)
        der = trajectories.derive(jnp.asarray(e["done"], bool), jnp.asarray(e["reward"]), jnp.asarray(e["valid"]),
                                  jnp.asarray(e["term"]), gamma)
        value, next_value = rng.normal(size=(T, N)), rng.normal(size=(T, N))
        v_start = np.take_along_axis(value, np.asarray(der.start), axis=0)  # V[b_i[t]]
        adv, ret = gae_jit(der.reward, der.discount, der.term, jnp.asarray(v_start, jnp.float32),
                           jnp.asarray(next_value, jnp.float32), der.loss, lam)
        adv, ret = np.asarray(adv), np.asarray(ret)  # [N, T]
        for i in range(N):
            want = ref_gae(e["done"][:, i].tolist(), e["reward"], e["valid"], e["term"], value[:, i].tolist(),
                           next_value[:, i].tolist(), gamma, lam)
            for t in range(T):
                if t in want:
                    assert adv[i, t] == pytest.approx(want[t][0], abs=1e-4)
                    assert ret[i, t] == pytest.approx(want[t][1], abs=1e-4)
                else:  # the agent is busy (or the step is padding): no advantage there
                    assert adv[i, t] == 0.0 and ret[i, t] == 0.0
            if want:
                last = max(want)
                checked_terminal += e["term"][last]
                checked_limit += 1 - e["term"][last]
    assert checked_terminal >= 5 and checked_limit >= 5  # both kinds of end were exercised


def test_macro_gae_with_lambda_one_is_the_bootstrapped_macro_return():
    """λ = 1 (and V'_k = V_{k+1}, as the critics give): A_k + V_k = Σ_j (Π_{l<j} γ^τ_{k+l}) R_{k+j}
    + (Π γ^τ)·V' at a time-limit end."""
    r, g = [1.0, 2.0, 4.0], [0.9, 0.81, 0.9]
    mask = jnp.array([1, 0, 1, 1], bool)
    put = lambda xs: jnp.array([xs[0], 0.0, xs[1], xs[2]], jnp.float32)  # noqa: E731
    boot = 5.0
    _, ret = ppo.macro_gae(put(r), put(g), jnp.zeros(4), put([0.3, -0.2, 0.1]), put([-0.2, 0.1, boot]), mask, 1.0)
    want = [r[0] + g[0] * (r[1] + g[1] * (r[2] + g[2] * boot)), r[1] + g[1] * (r[2] + g[2] * boot), r[2] + g[2] * boot]
    np.testing.assert_allclose(np.asarray(ret)[[0, 2, 3]], want, rtol=1e-6)
    _, ret_t = ppo.macro_gae(put(r), put(g), jnp.array([0, 0, 0, 1.0]), put([0.3, -0.2, 0.1]),
                             put([-0.2, 0.1, boot]), mask, 1.0)
    assert float(ret_t[3]) == pytest.approx(r[2])  # a terminal end does not bootstrap


# ------------------------------------------------------------------------- the objectives
def test_clipped_surrogate_and_gradient_match_hand_computation():
    ratio = np.array([0.5, 1.1, 1.5, 0.7, 2.0])
    adv = np.array([1.0, -1.0, 1.0, -1.0, 3.0])
    mask = jnp.array([1, 1, 1, 1, 0], bool)  # the last entry is off the loss mask
    logp_old = jnp.array([-1.0, -0.5, -2.0, -0.1, -0.3])
    logp = logp_old + jnp.log(jnp.asarray(ratio, jnp.float32))
    loss, frac = ppo.clipped_surrogate(logp, logp_old, jnp.asarray(adv, jnp.float32), mask, 0.2)
    # min(ρA, clip(ρ)A): 0.5 (unclipped), -1.1 (inside the range), 1.2 (clipped), -0.8 (clipped)
    assert float(loss) == pytest.approx(-(0.5 - 1.1 + 1.2 - 0.8) / 4, abs=1e-6)
    assert float(frac) == pytest.approx(3 / 4)  # |ρ − 1| > 0.2 at 0.5, 1.5, 0.7
    grad = jax.grad(lambda lp: ppo.clipped_surrogate(lp, logp_old, jnp.asarray(adv, jnp.float32), mask, 0.2)[0])(logp)
    # d/dlogp of −ρA/4 = −ρA/4 where the unclipped term is the minimum; 0 where the clip binds
    np.testing.assert_allclose(np.asarray(grad), [-0.5 / 4, 1.1 / 4, 0.0, 0.0, 0.0], atol=1e-6)


def test_value_loss_plain_and_clipped_match_hand_computation():
    v, v_old, target = jnp.array([1.0, 0.0, 2.0]), jnp.array([0.0, 0.0, 1.0]), jnp.array([3.0, -1.0, 1.0])
    mask = jnp.array([1, 1, 1], bool)
    assert float(ppo.value_loss(v, v_old, target, mask, None)) == pytest.approx((4 + 1 + 1) / 3)
    # clip 0.5: clipped values 0.5, 0.0, 1.5 -> errors 6.25, 1, 0.25; elementwise max with 4, 1, 1
    assert float(ppo.value_loss(v, v_old, target, mask, 0.5)) == pytest.approx((6.25 + 1 + 1) / 3)


def test_normalize_uses_only_the_masked_entries():
    x, mask = jnp.array([1.0, 3.0, 100.0]), jnp.array([1, 1, 0], bool)
    np.testing.assert_allclose(np.asarray(ppo.normalize(x, mask)), [-1.0, 1.0, 0.0], atol=1e-6)


# ---------------------------------------------------------------- replay equals rollout
def recording_act(algo: ppo.PPO, state: ppo.PPOState, eps: float, horizon: int):
    """The acting step of the method (``policy_step`` then ``choose``), logging the behaviour
    log-distribution and the acting-time critic values at every step."""
    base = algo.ac

    def act(carry, ts, key):
        h, hc, t, logs = carry
        h, _, logp = base.policy_step(state.actor.params, h, ts, jnp.asarray(eps))
        hc, v = base.critic_step(state.critic.params, hc, ts)
        logs = {"logp": logs["logp"].at[t].set(logp), "value": logs["value"].at[t].set(v)}
        return (h, hc, t + 1, logs), base.choose(logp, key)

    n_act, n_crit = base.carry0.shape[0], base.critic_carry0.shape[0]
    logs = {"logp": jnp.zeros((horizon, n_act, algo.env.max_actions)), "value": jnp.zeros((horizon, n_crit))}
    return act, (base.carry0, base.critic_carry0, jnp.zeros((), jnp.int32), logs)


@pytest.mark.parametrize("method,critic_input", [("mac-ippo", "history"), ("mac-mappo", "history"),
                                                 ("mac-mappo", "state")])
def test_replay_equals_rollout_and_advantages_are_the_reference_gae(method, critic_input):
    env, eps, gamma, lam = Workers(horizon=14), 0.3, 0.9, 0.8
    cfg = ppo.PPOConfig(algo=method, critic_input=critic_input, train_freq=4, n_envs=4, gamma=gamma,
                        gae_lambda=lam, normalize_advantages=False)
    algo = ppo.make_train(cfg, env)
    state = algo.init(jax.random.PRNGKey(5))
    act, carry0 = recording_act(algo, state, eps, env.horizon)
    ep, carry = run_cheap(lambda k: jax.vmap(lambda k: run_episode(env, act, carry0, k))(k),
                          jax.random.split(jax.random.PRNGKey(2), 4))
    d = run_cheap(lambda s, e: algo.prepare(s, e, jnp.asarray(eps)), state, ep)
    logs = carry[3]
    valid, done = np.asarray(ep.valid), np.asarray(ep.mac_done)
    assert valid.sum() >= 16 and done[valid].mean() < 0.9  # asynchronous episodes
    logp_old, v_old, adv, ret = (np.asarray(d[k]) for k in ("logp_old", "v_old", "adv", "ret"))
    acting_logp, acting_v = np.asarray(logs["logp"]), np.asarray(logs["value"])
    _, v_next = run_cheap(lambda p, s: algo.values(p, s, state.value_norm), state.critic.params, d["c_s"])
    v_next = np.asarray(v_next)
    joint_critic = method == "mac-mappo"
    checked = 0
    for b in range(valid.shape[0]):
        length = int(valid[b].sum())
        for i in range(env.num_agents):
            begin = [t for t in range(length) if t == 0 or done[b, t - 1, i]]
            start_of = {t: max(u for u in begin if u <= t) for t in range(length)}
            for t in np.flatnonzero(np.asarray(d["a_s"].loss[i, b])):
                m, s0 = int(ep.action[b, t, i]), start_of[t]
                assert logp_old[i, b, t] == pytest.approx(float(acting_logp[b, s0, i, m]), abs=1e-5)
                assert v_old[i, b, t] == pytest.approx(float(acting_v[b, s0, i]), abs=1e-5)
                if t + 1 < length:  # the next value is the acting-time value where the next one began
                    assert v_next[i, b, t] == pytest.approx(float(acting_v[b, t + 1, i]), abs=1e-5)
                checked += 1
            # the reference GAE of the acting-time values (V' of the final step from the learner)
            value = acting_v[b, :, i].tolist()
            nxt = [acting_v[b, t + 1, i] if t + 1 < length else v_next[i, b, t] for t in range(env.horizon)]
            want = ref_gae(done[b, :, i].astype(int).tolist(), np.asarray(ep.reward[b]).tolist(),
                           valid[b].astype(int).tolist(), np.asarray(ep.terminal[b]).astype(int).tolist(),
                           value, nxt, gamma, lam)
            for t in range(env.horizon):
                got = (adv[i, b, t], ret[i, b, t])
                assert got == pytest.approx(want.get(t, (0.0, 0.0)), abs=1e-4), (b, i, t)
    assert checked >= 8
    assert joint_critic == (algo.ac.cfg.algo == "mac-iaicc")


# ------------------------------------------------------------------- updates under jit/vmap
@pytest.mark.parametrize("method,extra", [
    ("mac-ippo", dict(critic_input="history", minibatches=2, value_clip=0.2, entropy_coef_end=0.0)),
    ("mac-mappo", dict(critic_input="state", value_norm=True, eps_start=0.5, eps_end=0.1, ref_collection=True)),
])
def test_update_runs_under_jit_vmap_over_seeds(method, extra):
    env = make("box-pushing-6x6", horizon=10)  # short: compile time dominates
    cfg = ppo.PPOConfig(algo=method, train_freq=4, n_envs=4 if not extra.get("ref_collection") else 2, epochs=2,
                        **extra)
    algo = ppo.make_train(cfg, env)
    states = jax.tree.map(lambda *x: jnp.stack(x), *[algo.init(jax.random.PRNGKey(s)) for s in (0, 1)])
    update = jax.jit(jax.vmap(lambda s: algo.update(s, 1))).lower(states).compile(CHEAP)
    first, m1 = update(states)
    second, m2 = update(first)
    for m in (m1, m2):
        for name, v in m.items():
            assert v.shape == (2, 1) and np.all(np.isfinite(np.asarray(v))), name
    np.testing.assert_array_equal(np.asarray(second.episodes), [8, 8])
    assert np.all(np.asarray(second.env_steps) > np.asarray(first.env_steps))
    leaves = lambda t: jax.tree.leaves(t)  # noqa: E731
    assert not all(np.array_equal(x, y) for x, y in zip(leaves(first.actor.params), leaves(states.actor.params)))
    assert not all(np.array_equal(x, y) for x, y in zip(leaves(first.critic.params), leaves(states.critic.params)))
    if cfg.value_norm:
        assert np.all(np.asarray(second.value_norm.debias) > np.asarray(first.value_norm.debias))


@pytest.mark.parametrize("method", ["mac-ippo", "mac-mappo"])
def test_update_on_the_cut_batch_equals_the_update_on_the_full_horizon(method):
    """``prefix_cuts``: cutting the padded horizon to the batch's longest episode (over every
    vmapped seed) changes nothing, value normalisation and minibatches included."""
    H = 40  # cuts at 16, 24 and 40
    batches = [random_episodes(s, n, H) for s, n in ((1, [7, 12, 3, 9]), (2, [19, 5, 8, 2]), (3, [31, 9, 4, 6]))]
    stack = lambda a, b: jax.tree.map(lambda *x: jnp.stack(x), a, b)  # noqa: E731
    results = {}
    for cuts in (1, 3):
        cfg = ppo.PPOConfig(algo=method, train_freq=4, n_envs=4, epochs=2, minibatches=2, value_norm=True,
                            value_clip=0.2, prefix_cuts=cuts)
        algo = ppo.make_train(cfg, Workers())
        states = jax.tree.map(lambda *x: jnp.stack(x), *[algo.init(jax.random.PRNGKey(s)) for s in (0, 1)])
        learn = jax.vmap(lambda s, ep, k: algo.learn(s, ep, jnp.float32(0.1), jnp.float32(0.01), k))
        keys = jax.random.split(jax.random.PRNGKey(7), 2)
        results[cuts] = [run_cheap(learn, states, b, keys) for b in (stack(batches[0], batches[1]),
                                                                      stack(batches[0], batches[2]))]
    for full, cut in zip(results[1], results[3]):
        for x, y in zip(jax.tree.leaves(full), jax.tree.leaves(cut)):
            np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=1e-5, atol=1e-6)


def test_validate_names_the_fix():
    with pytest.raises(ConfigError, match="minibatches"):
        experiment.resolve_config("box-pushing-6x6", "mac-mappo", overrides={"minibatches": 3})
    with pytest.raises(ConfigError, match="gae_lambda"):
        experiment.resolve_config("box-pushing-6x6", "mac-ippo", overrides={"gae_lambda": 1.5})


def test_ref_evaluation_averages_the_first_episodes_to_finish():
    """``ref_evaluation`` reaches PPO's evaluation: the mean return of the first ``eval_episodes``
    of ``n_envs`` auto-resetting envs to finish (the collector the actor-critic tests check)."""
    env, key = Workers(horizon=6), jax.random.PRNGKey(5)
    cfg = ppo.PPOConfig(algo="mac-mappo", critic_input="state", train_freq=6, n_envs=6, eval_episodes=2,
                        ref_evaluation=True)
    algo = ppo.make_train(cfg, env)
    state = algo.init(jax.random.PRNGKey(0))
    act = algo.greedy_act(state)
    first, _ = run_cheap(lambda k: ac.collect_first_finished(env, act, algo.carry0, k, 6, 2), key)
    want = np.sum(np.asarray(first.reward) * cfg.gamma ** np.arange(env.horizon), axis=-1).mean()
    np.testing.assert_allclose(float(run_cheap(algo.evaluate, state, key)), want, rtol=1e-6)


def test_both_methods_are_registered():
    for method in ppo.METHODS:
        assert isinstance(experiment.resolve_config("box-pushing-6x6", method), ppo.PPOConfig)


# ------------------------------------------------------------------------------ learning
def test_mappo_learns_the_toy_task():
    """Two workers, long jobs pay best: a few PPO updates raise the evaluation return well above
    the untrained policy's (the same seeds, 100 evaluation episodes each)."""
    env = Workers(horizon=12)
    cfg = ppo.PPOConfig(algo="mac-mappo", train_freq=16, n_envs=16, gamma=0.95, actor_lr=3e-3, critic_lr=3e-3,
                        epochs=4, minibatches=2, entropy_coef=0.0, eval_episodes=100)
    algo = ppo.make_train(cfg, env)
    states = jax.vmap(algo.init)(jax.random.split(jax.random.PRNGKey(0), 2))
    keys = jax.random.split(jax.random.PRNGKey(1), 2)
    evaluate = jax.jit(jax.vmap(algo.evaluate))
    before = np.asarray(evaluate(states, keys))
    trained, metrics = jax.jit(jax.vmap(lambda s: algo.update(s, 40)))(states)
    after = np.asarray(evaluate(trained, keys))
    assert np.all(after > before + 0.5), (before, after)
    assert np.all(np.isfinite(np.asarray(metrics["critic_loss"])))


def test_target_kl_ends_the_update_at_the_first_minibatch_past_it():
    """``target_kl``: the first minibatch is always taken (π_θ = π_old there, KL 0); a tiny bound
    stops right after it, as one epoch of one minibatch does; a bound never reached changes nothing."""
    ep = random_episodes(1, [7, 12, 3, 9], 24)
    key = jax.random.PRNGKey(7)

    def learn(**fields):
        cfg = ppo.PPOConfig(algo="mac-mappo", train_freq=4, n_envs=4, **fields)
        algo = ppo.make_train(cfg, Workers())
        return run_cheap(lambda s, e, k: algo.learn(s, e, jnp.float32(0.1), jnp.float32(0.01), k),
                         algo.init(jax.random.PRNGKey(0)), ep, key)

    full, m_full = learn(epochs=4, minibatches=2)
    never, m_never = learn(epochs=4, minibatches=2, target_kl=1e9)
    assert float(m_full["update_steps"]) == float(m_never["update_steps"]) == 8
    for x, y in zip(jax.tree.leaves(full), jax.tree.leaves(never)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    once, m_once = learn(epochs=4, minibatches=1, target_kl=1e-12)
    one_epoch, _ = learn(epochs=1, minibatches=1)
    assert float(m_once["update_steps"]) == 1
    for x, y in zip(jax.tree.leaves((once.actor, once.critic)), jax.tree.leaves((one_epoch.actor, one_epoch.critic))):
        np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=1e-5, atol=1e-6)
    with pytest.raises(ConfigError, match="target_kl"):
        experiment.resolve_config("box-pushing-6x6", "mac-mappo", overrides={"target_kl": 0})
