"""Strict test settings for the whole suite.

x64 is on so float64 tests mean float64; float32 tests pass explicit dtypes. Rank promotion
raises, so silent broadcasting between arrays of different rank is a test failure.
"""

import jax
from hypothesis import HealthCheck, settings

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_rank_promotion", "raise")

settings.register_profile(
    "lietraj",
    max_examples=25,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.load_profile("lietraj")
