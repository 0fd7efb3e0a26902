"""Actor-critic methods (spec §3.5, §5, §6, §10.5–§10.9) against pure-Python references.

* targets, advantages and loss masks of every method's critic stream vs loops written from the spec;
* the ε-mixture log-probabilities and Mac-CAC's joint-action masking, exhaustively on 2 × 3 actions;
* replay equals rollout: the scanned, masked learning-time nets reproduce what the step-by-step
  acting-time nets output while the episode was collected (toy asynchronous env, all methods);
* every method's update under ``jit(vmap)`` over two seeds on Box Pushing 6x6, macro and primitive.
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import macmarl.envs.box_pushing  # noqa: F401  (registers box-pushing-*)
from macmarl import experiment, trajectories
from macmarl.algos import actor_critic as ac
from macmarl.collect import Episode, collect, run_episode
from macmarl.config import ConfigError
from macmarl.envs import make
from macmarl.envs.core import TimeStep
from macmarl.envs.wrappers import LastActionObs
from macmarl.joint import joint_mask
from toy_env import Workers, random_episodes

GAMMA = 0.9
METHODS = ac.METHODS
CRITICS = ("history", "state")


# ------------------------------------------------------------------ pure-Python references
def ref_segments(done: list[int], reward: list[float], valid: list[int], gamma: float) -> list[tuple]:
    """Finished macro-actions of one sequence as (end e, start b, R = Σ γ^{u−b} r_u, G = γ^{e−b+1})."""
    segs, start = [], 0
    for t in range(len(done)):
        if not valid[t]:
            break
        if done[t]:
            ret = sum(gamma ** (u - start) * reward[u] for u in range(start, t + 1))
            segs.append((t, start, ret, gamma ** (t - start + 1)))
            start = t + 1
    return segs


def ref_targets(segs: list[tuple], term: list[int], boot: list[float], n: int) -> dict[int, float]:
    """Ĝ_k of spec §3.5 at each end step, with the window truncated at the sequence end."""
    n, out = max(n, 1), {}
    for k, (end, _, _, _) in enumerate(segs):
        nk = min(n, len(segs) - k)
        total, prod = 0.0, 1.0
        for j in range(nk):
            total += prod * segs[k + j][2]
            prod *= segs[k + j][3]
        last = segs[k + nk - 1][0]
        out[end] = total + prod * (1 - term[last]) * boot[last]
    return out


def ref_mixture(logits: list[float], real: list[bool], eps: float) -> list[float]:
    """log((1 − ε)·softmax + ε/|real|) over the real entries, −inf for padding."""
    exps = [math.exp(x) if r else 0.0 for x, r in zip(logits, real)]
    total, count = sum(exps), sum(real)
    return [math.log((1 - eps) * e / total + eps / count) if r else -math.inf for e, r in zip(exps, real)]


# ------------------------------------------------------------------------ hand-made batch
SPEC_DONE = [[0, 1], [1, 0], [0, 0], [0, 1], [1, 0], [1, 1]]  # the worked example of spec §2
OTHER_DONE = [[1, 0], [0, 0], [0, 1], [1, 1], [0, 0], [0, 1], [1, 0], [1, 1]]
T = 8


def hand_batch(seed: int = 0) -> tuple[Episode, dict]:
    """Two episodes of two agents: the spec's worked example (6 steps, time-limit end, 2 padding
    steps) and an 8-step episode ending terminally; random obs, states, rewards, actions."""
    rng = np.random.default_rng(seed)
    done = np.zeros((2, T, 2), bool)
    done[0, :6] = SPEC_DONE
    done[1] = OTHER_DONE
    valid = np.zeros((2, T), bool)
    valid[0, :6] = True
    valid[1] = True
    term = np.zeros((2, T), bool)
    term[1, 7] = True
    reward = np.where(valid, rng.integers(-3, 4, size=(2, T)), 0).astype(np.float32)
    f = lambda *s: jnp.asarray(rng.normal(size=s), jnp.float32)  # noqa: E731
    ep = Episode(obs=f(2, T, 2, 4), next_obs=f(2, T, 2, 4), state=f(2, T, 5), next_state=f(2, T, 5),
                 action=jnp.asarray(rng.integers(0, 3, size=(2, T, 2)), jnp.int32), mac_done=jnp.asarray(done),
                 reward=jnp.asarray(reward), terminal=jnp.asarray(term), valid=jnp.asarray(valid),
                 avail_next=jnp.ones((2, T, 2, 3), bool))
    raw = dict(done=done.astype(int).tolist(), valid=valid.astype(int).tolist(), term=term.astype(int).tolist(),
               reward=reward.tolist())
    return ep, raw


def sequence_of(raw: dict, b: int, member: int, seq: str) -> list[int]:
    done = raw["done"][b]
    return [row[member] for row in done] if seq == "agent" else [max(row) for row in done]


derive_jit = jax.jit(lambda ep: trajectories.derive_batch(ep.mac_done, ep.reward, ep.valid, ep.terminal, GAMMA))
build_stream_jit = jax.jit(ac.build_stream, static_argnums=(2, 3, 4))


@functools.cache
def targets_fn(n: int):
    return jax.jit(lambda s, term, boot: ac.n_step_targets(s, term, boot, n))


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("critic_input", CRITICS)
def test_critic_targets_advantages_and_masks_match_reference(method, critic_input):
    ep, raw = hand_batch()
    der = derive_jit(ep)
    (_, _), (hist_inputs, seq) = ac.LAYOUT[method]
    inputs = "state" if critic_input == "state" else hist_inputs
    s = build_stream_jit(ep, der, inputs, seq, (3, 3))
    members = s.loss.shape[0]
    assert members == (2 if seq == "agent" or inputs == "own" else 1)
    rng = np.random.default_rng(1)
    values = rng.normal(size=s.loss.shape).astype(np.float32)
    boot = rng.normal(size=s.loss.shape).astype(np.float32)
    for n in (0, 1, 3):
        targets = np.asarray(targets_fn(n)(s, der.term, jnp.asarray(boot)))
        adv = targets - np.asarray(ac.at_start(jnp.asarray(values), s.start))
        for c in range(members):
            for b in range(2):
                segs = ref_segments(sequence_of(raw, b, c, seq), raw["reward"][b], raw["valid"][b], GAMMA)
                want = ref_targets(segs, raw["term"][b], boot[c, b].tolist(), n)
                ends = sorted(want)
                np.testing.assert_array_equal(np.flatnonzero(np.asarray(s.loss[c, b])), ends)
                np.testing.assert_allclose(targets[c, b, ends], [want[e] for e in ends], rtol=1e-5, atol=1e-5)
                assert np.all(targets[c, b, np.setdiff1d(np.arange(T), ends)] == 0.0)
                # the prediction is the value at the step where the macro-action began
                want_adv = [want[e] - values[c, b, start] for e, start, _, _ in segs]
                np.testing.assert_allclose(adv[c, b, ends], want_adv, rtol=1e-5, atol=1e-5)


def test_iaicc_critic_advances_on_joint_points_but_learns_only_at_own_terminations():
    ep, _ = hand_batch()
    der = derive_jit(ep)
    s = build_stream_jit(ep, der, "joint", "agent", (3, 3))
    # spec §2 example: agent 1 ends at 1, 4, 5; agent 2 at 0, 3, 5; joint decision points 0,1,2,4,5
    np.testing.assert_array_equal(np.flatnonzero(np.asarray(s.loss[0, 0])), [1, 4, 5])
    np.testing.assert_array_equal(np.flatnonzero(np.asarray(s.loss[1, 0])), [0, 3, 5])
    for c in range(2):
        np.testing.assert_array_equal(np.asarray(s.update[c, 0]).astype(int), [1, 1, 1, 0, 1, 1, 0, 0])
    assert int(s.start[0, 0, 4]) == 2 and int(s.start[1, 0, 3]) == 1  # gathers V at b_i[t]
    # the joint critic of Naive / Mac-CAC learns at every joint termination instead
    j = build_stream_jit(ep, der, "joint", "joint", (3, 3))
    np.testing.assert_array_equal(np.flatnonzero(np.asarray(j.loss[0, 0])), [0, 1, 3, 4, 5])
    # agent i's loss steps are joint loss steps: Naive's joint advantage exists where each actor learns
    assert bool(jnp.all(~s.loss | j.loss))


def test_epsilon_schedule():
    cfg = ac.ActorCriticConfig(eps_start=1.0, eps_end=0.01, eps_stable_at=4000)
    got = [float(ac.epsilon(cfg, jnp.asarray(e))) for e in (0, 1000, 4000, 9000)]
    np.testing.assert_allclose(got, [1.0, 1.0 - 0.99 / 4, 0.01, 0.01], rtol=1e-6)


# ------------------------------------------------------------ ε-mixture and joint masking
@pytest.mark.parametrize("eps", [0.0, 0.01, 0.37, 1.0])
def test_mixture_log_probs_match_reference(eps):
    rng = np.random.default_rng(3)
    logits = rng.normal(size=(6, 4)).astype(np.float32) * 3
    real = np.array([[1, 1, 1, 1]] * 3 + [[1, 1, 1, 0]] * 2 + [[1, 0, 1, 0]], bool)
    got = np.asarray(ac.mixture_log_probs(jnp.asarray(logits), eps, jnp.asarray(real)))
    for row in range(6):
        want = ref_mixture(logits[row].tolist(), real[row].tolist(), eps)
        np.testing.assert_allclose(got[row], want, rtol=1e-5, atol=1e-6)
    probs = np.where(real, np.exp(got), 0.0).sum(-1)
    np.testing.assert_allclose(probs, 1.0, rtol=1e-5)
    grads = jax.grad(lambda x: ac.mixture_log_probs(x, eps, jnp.asarray(real))[:, 0].sum())(jnp.asarray(logits))
    assert np.all(np.isfinite(np.asarray(grads)))


@pytest.fixture(scope="module")
def toy_cac():
    algo = ac.make_train(ac.ActorCriticConfig(algo="mac-cac", train_freq=2, n_envs=2), Workers())
    state = algo.init(jax.random.PRNGKey(0))
    return algo, state, jax.jit(algo.policy_step), jax.jit(jax.vmap(algo.choose, in_axes=(None, 0)))


def toy_timestep(free, cur_mac, avail, rng) -> TimeStep:
    return TimeStep(obs=jnp.asarray(rng.normal(size=(2, 4)), jnp.float32), state=jnp.zeros(5),
                    reward=jnp.zeros(()), done=jnp.zeros((), bool), terminal=jnp.zeros((), bool),
                    mac_done=jnp.asarray(free), cur_mac=jnp.asarray(cur_mac, jnp.int32),
                    avail=jnp.asarray(avail))


AVAILS = ([[1, 1, 1], [1, 1, 1]], [[1, 0, 1], [1, 1, 1]], [[1, 1, 1], [0, 1, 0]], [[0, 1, 0], [1, 0, 1]])


def test_cac_joint_policy_respects_running_agents_exhaustively(toy_cac):
    """Every free/busy pattern × running actions × availability × ε on 2 agents × 3 actions:
    the acting distribution is π_ε restricted to joint actions that keep busy agents on their
    macro-action and give free agents available ones, renormalised."""
    algo, state, step, _ = toy_cac
    rng = np.random.default_rng(0)
    h = jnp.asarray(rng.normal(size=(1, 32)), jnp.float32)
    for free, cur, avail, eps in itertools.product(itertools.product([True, False], repeat=2),
                                                   itertools.product(range(3), repeat=2), AVAILS, (0.0, 0.5)):
        ts = toy_timestep(free, cur, avail, rng)
        _, logits, logp = step(state.actor.params, h, ts, jnp.asarray(eps))
        logits = np.asarray(logits[0], np.float64)
        soft = np.exp(logits - logits.max()) / np.exp(logits - logits.max()).sum()
        want = np.zeros(9)
        for m1, m2 in itertools.product(range(3), repeat=2):
            ok = all((avail[i][m] if free[i] else m == cur[i]) for i, m in enumerate((m1, m2)))
            want[3 * m1 + m2] = ((1 - eps) * soft[3 * m1 + m2] + eps / 9) * ok  # agent 1 most significant
        np.testing.assert_allclose(np.exp(np.asarray(logp[0])), want / want.sum(), rtol=1e-4, atol=1e-6)


def test_cac_sampled_actions_keep_busy_agents_and_follow_the_conditional(toy_cac):
    algo, state, step, choose = toy_cac
    rng = np.random.default_rng(1)
    keys = jax.random.split(jax.random.PRNGKey(2), 4000)
    for free, cur, avail in (((True, False), (0, 2), AVAILS[1]), ((False, True), (1, 0), AVAILS[2]),
                             ((True, True), (0, 0), AVAILS[3])):
        ts = toy_timestep(free, cur, avail, rng)
        _, _, logp = step(state.actor.params, jnp.zeros((1, 32)), ts, jnp.asarray(0.3))
        acts = np.asarray(choose(logp, keys))  # [4000, 2]
        for i in range(2):
            if free[i]:
                assert all(avail[i][a] for a in acts[:, i])
            else:
                assert np.all(acts[:, i] == cur[i])
        freq = np.bincount(acts[:, 0] * 3 + acts[:, 1], minlength=9) / len(acts)
        np.testing.assert_allclose(freq, np.exp(np.asarray(logp[0])), atol=0.03)


def test_busy_at_decision_on_the_spec_example():
    """busy_at_decision marks the agents still running at each step's joint decision point bJ[t]."""
    ep, _ = hand_batch()
    der = derive_jit(ep)
    busy = np.asarray(ac.busy_at_decision(ep, der))[0, :6].astype(int)
    # decision points 0,1,2,4,5 (step 3 belongs to the segment started at 2); new_i from spec §2
    np.testing.assert_array_equal(busy, [[0, 0], [1, 0], [0, 1], [0, 1], [1, 0], [0, 1]])


# ---------------------------------------------------------------- replay equals rollout
# XLA's CPU backend spends most of this file's time compiling; these one-off graphs run for
# milliseconds, so they are compiled with the cheap LLVM settings (same semantics, slower code).
CHEAP = {"xla_backend_optimization_level": 0, "xla_llvm_disable_expensive_passes": True}


def run_cheap(fn, *args):
    """``jax.jit(fn)(*args)``, compiled with :data:`CHEAP`."""
    return jax.jit(fn).lower(*args).compile(CHEAP)(*args)


def stack_init(algo: ac.ActorCritic, seeds) -> ac.ACState:
    """Per-seed states stacked on a leading axis (eager init reuses the compiled primitives)."""
    return jax.tree.map(lambda *x: jnp.stack(x), *[algo.init(jax.random.PRNGKey(s)) for s in seeds])


def recording_act(algo: ac.ActorCritic, state: ac.ACState, eps: float, horizon: int):
    """:meth:`ActorCritic.make_act`'s step (``policy_step`` then ``choose``) that also logs the
    acting-time actor outputs and the acting-time critic values of every step."""
    def act(carry, ts, key):
        h, hc, t, logs = carry
        h, logits, logp = algo.policy_step(state.actor.params, h, ts, jnp.asarray(eps))
        hc, v = algo.critic_step(state.critic.params, hc, ts)
        logs = {"logits": logs["logits"].at[t].set(logits), "logp": logs["logp"].at[t].set(logp),
                "value": logs["value"].at[t].set(v)}
        return (h, hc, t + 1, logs), algo.choose(logp, key)

    n_act, out = algo.carry0.shape[0], state.actor.params["params"]["fc4"]["bias"].shape[-1]
    logs = {"logits": jnp.zeros((horizon, n_act, out)), "logp": jnp.zeros((horizon, n_act, out)),
            "value": jnp.zeros((horizon, algo.critic_carry0.shape[0]))}
    return act, (algo.carry0, algo.critic_carry0, jnp.zeros((), jnp.int32), logs)


def sequence_done(ep: Episode, b: int, c: int, joint: bool, t: int) -> bool:
    """d of critic c's loss sequence at step t (agent c's own, or the joint one)."""
    done = np.asarray(ep.mac_done[b, t])
    return bool(done.any()) if joint else bool(done[c])


@pytest.mark.parametrize("method,last_action", [(m, False) for m in METHODS] + [("mac-iaicc", True)])
def test_replay_through_scanned_nets_equals_rollout(method, last_action):
    """Episodes of the asynchronous toy env, collected with the method's own acting step: the
    learning-time scans (GRU advanced only on the update masks) give the acting-time actor logits
    and history-critic values at every real step, and the critic prediction at each loss step is
    the acting-time value at the step where that macro-action began (also with the
    ``obs_last_action`` inputs)."""
    env = LastActionObs(Workers(horizon=14)) if last_action else Workers(horizon=14)
    algo = ac.make_train(ac.ActorCriticConfig(algo=method, train_freq=2, n_envs=2), env)
    state = algo.init(jax.random.PRNGKey(7))
    act, carry0 = recording_act(algo, state, 0.4, env.horizon)
    keys = jax.random.split(jax.random.PRNGKey(3), 4)
    ep, carry = run_cheap(lambda k: jax.vmap(lambda k: run_episode(env, act, carry0, k))(k), keys)
    logs = carry[3]
    der = derive_jit(ep)
    (a_in, a_seq), (c_in, c_seq) = ac.LAYOUT[method]
    a_s = build_stream_jit(ep, der, a_in, a_seq, env.num_actions)
    c_s = build_stream_jit(ep, der, c_in, c_seq, env.num_actions)
    logits, (values, _) = run_cheap(lambda a, c: (algo.actor_logits(state.actor.params, a),
                                                  algo.critic_values(state.critic.params, c)), a_s, c_s)
    valid = np.asarray(ep.valid)
    assert valid.sum() >= 16 and np.asarray(ep.mac_done)[valid].mean() < 0.9  # asynchronous episodes
    pred = np.asarray(ac.at_start(values, c_s.start))
    for b in range(valid.shape[0]):
        steps = np.flatnonzero(valid[b])
        np.testing.assert_allclose(np.asarray(logits[:, b, steps]), np.asarray(logs["logits"][b, steps]).swapaxes(0, 1),
                                   rtol=1e-5, atol=1e-5)
        np.testing.assert_allclose(np.asarray(values[:, b, steps]), np.asarray(logs["value"][b, steps]).T,
                                   rtol=1e-5, atol=1e-5)
        for c in range(values.shape[0]):
            for t in np.flatnonzero(np.asarray(c_s.loss[c, b])):
                start = max(u for u in range(t + 1) if u == 0 or sequence_done(ep, b, c, c_seq == "joint", u - 1))
                assert pred[c, b, t] == pytest.approx(float(logs["value"][b, start, c]), abs=1e-5)
        if method == "mac-cac":  # the conditional log-prob = the distribution the actor sampled from
            busy = ac.busy_at_decision(ep, der)[b]
            choice = jax.vmap(lambda f, m: joint_mask(f, m, jnp.ones((2, 3), bool), (3, 3)))(busy, ep.action[b])
            cond = ac.restrict(ac.mixture_log_probs(logits[0, b], 0.4, jnp.ones(9, bool)), choice)
            points = np.array([t for t in steps if bool(der.new_joint[b, t])])
            np.testing.assert_allclose(np.asarray(cond[points]), np.asarray(logs["logp"][b, points, 0]),
                                       rtol=1e-5, atol=1e-5)


def test_state_critic_replay_reads_the_state_at_the_start_step():
    env = Workers(horizon=14)
    algo = ac.make_train(ac.ActorCriticConfig(algo="mac-iaicc", critic_input="state", train_freq=2, n_envs=2), env)
    state = algo.init(jax.random.PRNGKey(7))
    act, carry0 = recording_act(algo, state, 0.4, env.horizon)
    ep, carry = run_cheap(lambda k: jax.vmap(lambda k: run_episode(env, act, carry0, k))(k),
                          jax.random.split(jax.random.PRNGKey(4), 4))
    der = derive_jit(ep)
    c_s = build_stream_jit(ep, der, "state", "agent", env.num_actions)
    values, _ = algo.critic_values(state.critic.params, c_s)
    pred = np.asarray(ac.at_start(values, c_s.start))
    loss = np.asarray(c_s.loss)
    start = np.asarray(der.start)  # b_i[t], [B, T, N]
    want = np.take_along_axis(np.asarray(carry[3]["value"]), start, axis=1)  # acting V_i(s) at b_i[t]
    np.testing.assert_allclose(pred.transpose(1, 2, 0)[loss.transpose(1, 2, 0)],
                               want[loss.transpose(1, 2, 0)], rtol=1e-5, atol=1e-5)


# ------------------------------------------------------------------ one update vs reference
LEARN_CASES = [  # Naive: joint advantage at each agent's own ends; CAC: start-step weight, conditional
    ("naive-mac-iacc", dict(critic_input="history", n_step_td=3)),
    ("mac-cac", dict(critic_input="history", n_step_td=0, pg_weight="start", cac_conditional_logprob=True)),
]


@pytest.mark.parametrize("method,extra", LEARN_CASES)
def test_update_losses_match_reference(method, extra):
    """The critic and actor losses of one update, recomputed with loops from spec §6 / §10.x on
    the learning-time net outputs: Σℓ(Ĝ − V[b])²/Σℓ with Ĝ bootstrapped from the target critic,
    and −Σℓ·γ^t·log π_ε(m|h)·Â/Σℓ with Â from the critic after its step."""
    eps = 0.3
    cfg = ac.ActorCriticConfig(algo=method, train_freq=2, n_envs=2, gamma=GAMMA, **extra)
    algo = ac.make_train(cfg, Workers())
    state = algo.init(jax.random.PRNGKey(5))
    ep, raw = hand_batch(2)
    actor, critic, metrics = run_cheap(lambda s, ep: algo.learn(s.actor, s.critic, ep, jnp.asarray(eps)), state, ep)
    der = derive_jit(ep)
    (a_in, a_seq), (c_in, c_seq) = ac.LAYOUT[method]
    a_s = build_stream_jit(ep, der, a_in, a_seq, (3, 3))
    c_s = build_stream_jit(ep, der, c_in, c_seq, (3, 3))
    v_old, _ = algo.critic_values(state.critic.params, c_s)
    _, boot = algo.critic_values(state.critic.target, c_s)
    v_new, _ = algo.critic_values(critic.params, c_s)
    logits = np.asarray(algo.actor_logits(state.actor.params, a_s), np.float64)
    v_old, boot, v_new = (np.asarray(x, np.float64) for x in (v_old, boot, v_new))
    joint_critic, joint_actor = c_seq == "joint", a_seq == "joint"
    c_losses, a_losses = [], []
    for c in range(v_old.shape[0]):
        total, count = 0.0, 0
        for b in range(2):
            segs = ref_segments(sequence_of(raw, b, c, c_seq), raw["reward"][b], raw["valid"][b], GAMMA)
            targets = ref_targets(segs, raw["term"][b], boot[c, b].tolist(), cfg.n_step_td)
            total += sum((targets[e] - v_old[c, b, start]) ** 2 for e, start, _, _ in segs)
            count += len(segs)
        c_losses.append(total / count)
    for a in range(logits.shape[0]):
        total, count = 0.0, 0
        for b in range(2):
            c = 0 if joint_critic else a
            segs = ref_segments(sequence_of(raw, b, c, c_seq), raw["reward"][b], raw["valid"][b], GAMMA)
            targets = ref_targets(segs, raw["term"][b], boot[c, b].tolist(), cfg.n_step_td)
            adv = {e: targets[e] - v_new[c, b, start] for e, start, _, _ in segs}
            done = raw["done"][b]
            for e, start, _, _ in ref_segments(sequence_of(raw, b, a, a_seq), raw["reward"][b], raw["valid"][b], GAMMA):
                m = np.asarray(ep.action[b, e])
                if joint_actor:
                    logp = ref_mixture(logits[a, b, e].tolist(), [True] * 9, eps)
                    new = [[1] * 2 if u == 0 else done[u - 1] for u in range(T)]  # new_j[t]
                    allowed = [all(new[start][j] or (k // 3, k % 3)[j] == m[j] for j in range(2)) for k in range(9)]
                    norm = math.log(sum(math.exp(x) for x, ok in zip(logp, allowed) if ok))
                    lp = logp[3 * m[0] + m[1]] - norm
                else:
                    lp = ref_mixture(logits[a, b, e].tolist(), [True] * 3, eps)[m[a]]
                weight = GAMMA ** (start if cfg.pg_weight == "start" else e)
                total += -weight * lp * adv[e]
                count += 1
        a_losses.append(total / count)
    assert float(metrics["critic_loss"]) == pytest.approx(np.mean(c_losses), rel=1e-4, abs=1e-5)
    assert float(metrics["actor_loss"]) == pytest.approx(np.mean(a_losses), rel=1e-4, abs=1e-5)
    assert not np.allclose(v_new, v_old)  # the advantage really used the updated critic


@pytest.mark.parametrize("method", ["mac-iaicc", "mac-cac"])
def test_learning_on_the_cut_batch_equals_learning_on_the_full_horizon(method):
    """``prefix_cuts``: the update on the batch cut to the shortest length holding its episodes
    (chosen over every vmapped seed) is the update on the whole padded horizon."""
    H = 40  # cuts at 16, 24 and 40
    batches = [random_episodes(1, [7, 12], H), random_episodes(2, [19, 5], H), random_episodes(3, [31, 9], H)]
    both = jax.tree.map(lambda *x: jnp.stack(x), batches[0], batches[1])  # live 19: cut 24
    wide = jax.tree.map(lambda *x: jnp.stack(x), batches[0], batches[2])  # live 31: whole horizon
    results = {}
    for cuts in (1, 3):
        cfg = ac.ActorCriticConfig(algo=method, train_freq=2, n_envs=2, gamma=GAMMA, n_step_td=2, prefix_cuts=cuts)
        algo = ac.make_train(cfg, Workers())
        states = stack_init(algo, (0, 1))
        learn = jax.vmap(lambda s, ep: algo.learn(s.actor, s.critic, ep, jnp.float32(0.2)))
        results[cuts] = [run_cheap(learn, states, b) for b in (both, wide)]
    for full, cut in zip(results[1], results[3]):
        for x, y in zip(jax.tree.leaves(full), jax.tree.leaves(cut)):
            np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=1e-5, atol=1e-6)


# ------------------------------------------------------------------- updates under jit/vmap
UPDATE_CASES = [  # each method once with each critic input across the two envs
    ("mac-iac", "history", False), ("mac-cac", "history", False), ("naive-mac-iacc", "state", False),
    ("mac-iaicc", "state", False), ("mac-iac", "state", True), ("mac-cac", "state", True),
    ("naive-mac-iacc", "history", True), ("mac-iaicc", "history", True),
]


@pytest.mark.parametrize("method,critic_input,primitive", UPDATE_CASES)
def test_update_runs_under_jit_vmap_over_seeds(method, critic_input, primitive):
    env = make("box-pushing-6x6", primitive=primitive, horizon=10)  # short: compile time dominates
    waves = 2 if (method, primitive) == ("mac-cac", True) else 1  # one case collects in two waves
    cfg = ac.ActorCriticConfig(algo=method, critic_input=critic_input, train_freq=2 * waves, n_envs=2, n_step_td=3,
                               c_target_update_freq=4 * waves,
                               cac_conditional_logprob=method == "mac-cac" and primitive,
                               ref_collection=(method, primitive) == ("mac-iac", True))
    algo = ac.make_train(cfg, env)
    states = stack_init(algo, (0, 1))
    update = jax.jit(jax.vmap(lambda s: algo.update(s, 1))).lower(states).compile(CHEAP)
    first, m1 = update(states)
    second, m2 = update(first)
    for m in (m1, m2):
        for name, v in m.items():
            assert v.shape == (2, 1) and np.all(np.isfinite(np.asarray(v))), name
    np.testing.assert_array_equal(np.asarray(second.episodes), [2 * cfg.train_freq] * 2)
    assert np.all(np.asarray(first.env_steps) > 0)
    assert np.all(np.asarray(second.env_steps) > np.asarray(first.env_steps))
    np.testing.assert_allclose(np.asarray(m1["epsilon"]), 1.0)
    same = lambda a, b: all(np.array_equal(x, y) for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)))  # noqa: E731
    # the critic target is copied once the episode count reaches a multiple of c_target_update_freq
    assert same(first.critic.target, states.critic.params) and not same(first.critic.params, states.critic.params)
    assert same(second.critic.target, second.critic.params)
    assert not same(second.actor.params, states.actor.params)
    assert not np.array_equal(*np.asarray(jax.tree.leaves(second.actor.params)[0]))  # the seeds differ


@pytest.mark.parametrize("method", ["mac-iac", "mac-iaicc"])
def test_update_runs_on_overcooked_under_vmap_over_seeds(method):
    """Overcooked's planner is custom-vmapped inside the collectors' loops (a regression: its
    constants were batched there, which it refuses)."""
    env = make("overcooked-a", horizon=12)
    cfg = ac.ActorCriticConfig(algo=method, train_freq=2, n_envs=2, n_step_td=3, c_target_update_freq=4)
    algo = ac.make_train(cfg, env)
    states = stack_init(algo, (0, 1))
    update = jax.jit(jax.vmap(lambda s: algo.update(s, 1))).lower(states).compile(CHEAP)
    after, metrics = update(states)
    assert all(np.all(np.isfinite(np.asarray(v))) for v in metrics.values())
    np.testing.assert_array_equal(np.asarray(after.episodes), [cfg.train_freq] * 2)
    assert np.all(np.asarray(after.env_steps) > 0)


@pytest.mark.parametrize("n_envs,count,horizon", [(3, 4, 6), (6, 2, 3)])  # the second: 6 end on one step, 2 kept
def test_ref_collection_keeps_the_last_episodes_to_finish(n_envs, count, horizon):
    """collect_first_finished against a Python-list runner with the same keys: auto-resetting envs,
    stop once `count` episodes finished, keep the last `count` (lower env index first per step)."""
    env = Workers(horizon=horizon)
    algo = ac.make_train(ac.ActorCriticConfig(algo="mac-iac", train_freq=count, n_envs=n_envs), env)
    state = algo.init(jax.random.PRNGKey(0))
    act = algo.make_act(state.actor.params, jnp.asarray(0.8))
    key = jax.random.PRNGKey(11)
    got, steps = run_cheap(lambda k: ac.collect_first_finished(env, act, algo.carry0, k, n_envs, count), key)

    reset = jax.jit(jax.vmap(env.reset))
    step = jax.jit(lambda k, s, c, ts: (lambda ca: (ca, jax.vmap(env.step)(k[1], s, ca[1])))(
        jax.vmap(act)(c, ts, k[0])))
    k_reset, key = jax.random.split(key)
    states, ts = reset(jax.random.split(k_reset, n_envs))
    carries = jnp.broadcast_to(algo.carry0, (n_envs, *algo.carry0.shape))
    running, finished, n_steps, most = [[] for _ in range(n_envs)], [], 0, 0
    while len(finished) < count:
        key, k_act, k_step, k_reset = jax.random.split(key, 4)
        (carries, _), (new_states, nts) = step((jax.random.split(k_act, n_envs), jax.random.split(k_step, n_envs)),
                                               states, carries, ts)
        fresh_states, fresh_ts = reset(jax.random.split(k_reset, n_envs))
        n_steps += n_envs
        for e in range(n_envs):
            running[e].append((np.asarray(ts.obs[e]), np.asarray(nts.cur_mac[e]), float(nts.reward[e])))
            if bool(nts.done[e]):
                finished.append(running[e])
                running[e] = []
        done = np.asarray(nts.done)[:, None]
        most = max(most, int(done.sum()))
        pick = lambda a, b: jnp.where(done.reshape((-1,) + (1,) * (a.ndim - 1)), a, b)  # noqa: E731
        states, ts = jax.tree.map(pick, (fresh_states, fresh_ts), (new_states, nts))
        carries = jnp.where(done[:, :, None], algo.carry0[None], carries)
    want = finished[-count:]
    assert (most > count) == (n_envs > count)  # the overflow case is exercised where it can occur
    assert int(steps) == n_steps
    # the FIFO of `count` slots holds the last `count` episodes in rotated order
    order = [(len(finished) - count + j) % count for j in range(count)]
    for slot, episode in zip(order, want):
        length = len(episode)
        np.testing.assert_array_equal(np.asarray(got.valid[slot]), np.arange(env.horizon) < length)
        np.testing.assert_allclose(np.asarray(got.obs[slot, :length]), np.stack([o for o, _, _ in episode]))
        np.testing.assert_array_equal(np.asarray(got.action[slot, :length]), np.stack([a for _, a, _ in episode]))
        np.testing.assert_allclose(np.asarray(got.reward[slot, :length]), [r for _, _, r in episode])


def test_ref_evaluation_averages_the_first_episodes_to_finish():
    """With ``ref_evaluation`` an evaluation is the mean return of collect_first_finished's
    ``eval_episodes`` episodes over ``n_envs`` envs; without it, of ``eval_episodes`` fresh ones."""
    env, key = Workers(horizon=6), jax.random.PRNGKey(5)
    cfg = ac.ActorCriticConfig(algo="mac-iac", train_freq=6, n_envs=6, eval_episodes=2)
    plain, ref = ac.make_train(cfg, env), ac.make_train(dataclasses.replace(cfg, ref_evaluation=True), env)
    state = plain.init(jax.random.PRNGKey(0))
    act = plain.greedy_act(state)
    discounted = lambda ep: np.sum(np.asarray(ep.reward) * cfg.gamma ** np.arange(env.horizon), axis=-1)  # noqa: E731
    first, _ = run_cheap(lambda k: ac.collect_first_finished(env, act, plain.carry0, k, 6, 2), key)
    fresh = run_cheap(lambda k: collect(env, act, plain.carry0, k, 2), key)
    np.testing.assert_allclose(float(run_cheap(ref.evaluate, state, key)), discounted(first).mean(), rtol=1e-6)
    np.testing.assert_allclose(float(run_cheap(plain.evaluate, state, key)), discounted(fresh).mean(), rtol=1e-6)


# ------------------------------------------------------------------------ configs & presets
def test_validate_names_the_fix():
    with pytest.raises(ConfigError, match="multiple of n_envs"):
        ac.ActorCriticConfig(train_freq=16, n_envs=6).validate()
    with pytest.raises(ConfigError, match="n_step_td"):
        ac.ActorCriticConfig(n_step_td=-1).validate()


@pytest.mark.parametrize("n", [6, 8, 10, 12, 14])
def test_presets_resolve(n):
    env = f"box-pushing-{n}x{n}"
    for algo in METHODS:
        cfg = experiment.resolve_config(env, algo)
        assert isinstance(cfg, ac.ActorCriticConfig) and cfg.algo == algo and not cfg.primitive
        assert cfg.critic_input == ("state" if algo in ("naive-mac-iacc", "mac-iaicc") else "history")
        assert cfg.gamma == 0.98 and cfg.eps_end == 0.01 and cfg.total_episodes == 40_000
    for algo in ("mac-iac", "mac-cac"):
        assert experiment.resolve_config(env, algo, primitive=True).primitive
    six = experiment.resolve_config("box-pushing-6x6", "mac-cac")
    assert (six.actor_lr, six.critic_lr, six.train_freq, six.n_envs, six.c_target_update_freq, six.n_step_td) == (
        1e-3, 3e-3, 2, 2, 64, 3)
