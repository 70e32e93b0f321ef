"""Shared fixtures: the paper's plant and designs, written out from the paper (Section 4.4)."""
import os

import pytest
from hypothesis import settings

from tmd_control.params import config_from_dict

settings.register_profile("ci", max_examples=60, deadline=None)
settings.load_profile("ci")

HERE = os.path.dirname(__file__)
ROOT = os.path.dirname(HERE)
PAPER_PLANT = dict(m1=10.0, m2=0.2, k1=10.0, k2=3.0, c1=10.0, c2=2.0)


def cfg(plant=None, design=None, control=None):
    """A Config from partial dicts over the paper's case (r1 = 1, r2 = 1e-4, c1a = 500)."""
    return config_from_dict({
        "plant": {**PAPER_PLANT, **(plant or {})},
        "design": {**dict(r1=1.0, r2=1e-4, c1a=500.0), **(design or {})},
        "control": {**dict(rate_hz=10000.0, delay_steps=1), **(control or {})}})


@pytest.fixture
def config_dir():
    return os.path.join(ROOT, "config")
