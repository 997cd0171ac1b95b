"""Hypothesis settings for the config fuzz tests, chosen by ``ROBOLOC_HYPOTHESIS_PROFILE``.

``bounded`` (the default, what ``make test`` runs): 200 examples a test, derandomized so that
every run tries the same inputs.  ``fuzz`` (``make fuzz``): 10,000 examples a test, seeded
from the command line (``--hypothesis-seed``).  Each load is held to issue 13's 5 s by
tests/config/_budget.py; an example runs up to five loaders, so its deadline is 15 s.  Neither
profile keeps an example database in the work tree.
"""

from __future__ import annotations

import os
from datetime import timedelta

from hypothesis import HealthCheck, settings

for name, examples in (("bounded", 200), ("fuzz", 10_000)):
    settings.register_profile(
        name,
        max_examples=examples,
        derandomize=name == "bounded",
        deadline=timedelta(seconds=15),
        database=None,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
    )
settings.load_profile(os.environ.get("ROBOLOC_HYPOTHESIS_PROFILE", "bounded"))
