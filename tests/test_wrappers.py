"""The observation wrapper LastActionObs (actor-critic ``obs_last_action``, spec §4)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from macmarl.envs import make
from macmarl.envs.check import check_env
from macmarl.envs.wrappers import LastActionObs
from macmarl.experiment import make_env, resolve_config
from toy_env import Workers


def scripted_steps(env, actions, key=0):
    """Timesteps of ``env`` driven by a fixed list of joint actions (jitted step)."""
    step = jax.jit(env.step)
    state, ts = env.reset(jax.random.PRNGKey(key))
    out = [ts]
    for a in actions:
        state, ts = step(jax.random.PRNGKey(1), state, jnp.asarray(a))
        out.append(ts)
    return out


def test_appends_one_hot_of_the_last_finished_macro_action():
    inner, wrapped = Workers(horizon=12), LastActionObs(Workers(horizon=12))
    assert wrapped.obs_sizes == (7, 7) and wrapped.num_actions == inner.num_actions
    plan = [(2, 1), (0, 0), (0, 2), (1, 0), (0, 0), (0, 0)]  # long vs short job, then more
    plain, got = scripted_steps(inner, plan), scripted_steps(wrapped, plan)
    last = np.full(2, -1)
    for t, (p, g) in enumerate(zip(plain, got)):
        if t > 0:
            last = np.where(np.asarray(p.mac_done), np.asarray(p.cur_mac), last)
        np.testing.assert_array_equal(np.asarray(g.obs)[:, :4], np.asarray(p.obs))
        expect = np.stack([np.eye(3)[a] if a >= 0 else np.zeros(3) for a in last])
        np.testing.assert_array_equal(np.asarray(g.obs)[:, 4:], expect)
        for field in ("reward", "done", "mac_done", "cur_mac", "state", "avail"):
            np.testing.assert_array_equal(np.asarray(getattr(g, field)), np.asarray(getattr(p, field)))
    assert (last >= 0).all()  # the plan finished a macro-action of each agent


def test_wrapped_env_keeps_the_contract_and_heterogeneous_padding():
    check_env(LastActionObs(Workers(horizon=8)))
    env = LastActionObs(make("warehouse-a"))  # heterogeneous agents: sizes differ per agent
    base = make("warehouse-a")
    assert env.obs_sizes == tuple(o + a for o, a in zip(base.obs_sizes, base.num_actions))
    _, ts = env.reset(jax.random.PRNGKey(0))
    assert ts.obs.shape == (env.num_agents, max(env.obs_sizes))
    np.testing.assert_array_equal(np.asarray(ts.obs)[~np.asarray(env.obs_padding_mask)], 0.0)


def test_config_flag_wraps_the_training_env():
    cfg = resolve_config("box-pushing-6x6", "mac-iaicc", overrides={"obs_last_action": True})
    env = make_env(cfg)
    base = make("box-pushing-6x6")
    assert isinstance(env, LastActionObs)
    assert env.obs_sizes == tuple(o + a for o, a in zip(base.obs_sizes, base.num_actions))
    assert not isinstance(make_env(resolve_config("box-pushing-6x6", "mac-iaicc")), LastActionObs)


@pytest.mark.parametrize("bad", ["maybe", 2])
def test_flag_must_be_a_bool(bad):
    from macmarl.config import ConfigError
    with pytest.raises(ConfigError, match="obs_last_action"):
        resolve_config("box-pushing-6x6", "mac-iaicc", overrides={"obs_last_action": bad})


def test_wrapped_env_renders_like_the_domain():
    env, base = LastActionObs(make("box-pushing-6x6")), make("box-pushing-6x6")
    s, _ = env.reset(jax.random.PRNGKey(0))
    b, _ = base.reset(jax.random.PRNGKey(0))
    np.testing.assert_array_equal(env.render(s), base.render(b))
