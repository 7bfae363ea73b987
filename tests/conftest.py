import os

import numpy as np
import pytest

os.environ.setdefault("MPLBACKEND", "Agg")
# no background compile from the suite (the tiered start of superr.kernels): a cold cache
# compiles in the process, as "numba" does; tests of the tiered start set it themselves
os.environ["SUPERR_BACKGROUND_COMPILE"] = "0"


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
