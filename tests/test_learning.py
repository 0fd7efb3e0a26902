"""Learning checks (slow): methods reach a return threshold within a budget on small domains.

The paper-budget runs over 5 seeds are `benchmarks/learn_value_based.py` and
`benchmarks/learn_actor_critic.py`; these are the short versions CI can afford.
"""

import numpy as np
import pytest

from macmarl.experiment import CONFIG_DIR, make_env, resolve_config, train

pytestmark = pytest.mark.slow


def test_mac_cen_q_learns_the_joint_push_on_6x6():
    """The README's quickstart setting: 4 seeds, 1500 episodes; >= 0.9 x optimal in >= 3 of 4."""
    cfg = resolve_config("box-pushing-6x6", "mac-cen-q", CONFIG_DIR / "quickstart" / "mac-cen-q.yaml")
    result = train(cfg, seeds=range(4), progress=False)
    ratio = result.final_returns() / make_env(cfg).optimal_return
    assert np.sum(ratio >= 0.9) >= 3, ratio
