"""check_env accepts a correct user env and names the fault in broken ones."""

import jax.numpy as jnp
import pytest

from macmarl.envs import make, names
from macmarl.envs.check import EnvCheckError, check_env
from toy_env import Workers


def test_user_env_passes():
    check_env(Workers())
    check_env(Workers(primitive=True))


class ObsChangesWhileBusy(Workers):
    def step_env(self, key, s, actions, free):
        s, res = super().step_env(key, s, actions, free)
        return s, res._replace(obs=res.obs + s.left[:, None].astype(jnp.float32))


class ReportsRequestNotExecuted(Workers):
    def step_env(self, key, s, actions, free):
        s, res = super().step_env(key, s, actions, free)
        return s, res._replace(cur_mac=actions)


class WrongObsShape(Workers):
    def reset_env(self, key):
        s, obs = super().reset_env(key)
        return s, obs[:, :3]


class BadNames(Workers):
    def __init__(self):
        super().__init__()
        self.action_names = (("rest", "short"),) * 2


@pytest.mark.parametrize(
    "env, fault",
    [
        (ObsChangesWhileBusy(), "obs of busy agent"),
        (ReportsRequestNotExecuted(), "cur_mac of agent"),
        (WrongObsShape(), "timestep.obs has shape"),
        (BadNames(), "action_names"),
    ],
)
def test_broken_envs_are_named(env, fault):
    with pytest.raises(EnvCheckError, match=fault):
        check_env(env)


REPRESENTATIVE = [("box-pushing-6x6", False), ("box-pushing-14x14", True), ("overcooked-b", False),
                  ("overcooked-a", True), ("warehouse-a", False), ("warehouse-d", False)]


@pytest.mark.parametrize("name, primitive", REPRESENTATIVE)
def test_representative_envs_pass(name, primitive):
    check_env(make(name, primitive=True) if primitive else make(name), episodes=2)


@pytest.mark.slow
@pytest.mark.parametrize("name", names())
def test_every_registered_env_passes(name):
    check_env(make(name), episodes=2)
