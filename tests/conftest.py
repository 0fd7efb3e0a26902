import os
import sys

sys.path.insert(0, os.path.dirname(__file__))

import pytest


@pytest.fixture
def fake_algo(monkeypatch):
    """Register the trivial algorithm of ``tests/fake_algo.py`` as ``"fake"`` (compiles in well under a second)."""
    from macmarl import experiment

    monkeypatch.setitem(experiment.ALGOS, "fake", experiment.AlgoEntry("fake_algo", "FakeConfig"))
    return "fake"
