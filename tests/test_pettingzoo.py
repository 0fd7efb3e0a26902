"""The PettingZoo export passes PettingZoo's own parallel API test."""

import pytest

pytest.importorskip("pettingzoo")
from pettingzoo.test import parallel_api_test  # noqa: E402

from macmarl.envs import make, names  # noqa: E402
from macmarl.envs.pettingzoo import to_pettingzoo  # noqa: E402
from toy_env import Workers  # noqa: E402


def test_user_env_passes_parallel_api_test():
    parallel_api_test(to_pettingzoo(Workers()), num_cycles=50)


def test_infos_carry_macro_bookkeeping():
    pz = to_pettingzoo(Workers())
    obs, infos = pz.reset(seed=1)
    assert obs["agent_0"].shape == (4,)
    assert all(info["mac_done"] for info in infos.values())
    obs, rew, term, trunc, infos = pz.step({"agent_0": 2, "agent_1": 0})
    assert infos["agent_0"] == {**infos["agent_0"], "mac_done": False, "cur_mac": 2}
    assert infos["agent_1"]["mac_done"] and infos["agent_1"]["cur_mac"] == 0


@pytest.mark.parametrize("name", [n for n in names() if n.endswith(("6x6", "-a"))])
def test_paper_envs_pass_parallel_api_test(name):
    parallel_api_test(to_pettingzoo(make(name)), num_cycles=30)
