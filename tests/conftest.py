import os

import numpy as np
import pytest
from hypothesis import settings

# Bounded example counts keep the suite within minutes on two cores; CI uses the same profile.
settings.register_profile("ci", max_examples=60, deadline=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)
