"""Shared test settings: hypothesis runs are seeded and reproducible."""

from hypothesis import HealthCheck, settings

settings.register_profile(
    "flexfollow",
    derandomize=True,
    deadline=None,
    max_examples=150,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.load_profile("flexfollow")
