"""Shared test configuration of both distributions: hypothesis profiles ("ci": 50 examples, no
deadline; "dev": defaults).

Pick one with the HYPOTHESIS_PROFILE environment variable (default "dev").
"""

import os

from hypothesis import settings

settings.register_profile("ci", max_examples=50, deadline=None)
settings.register_profile("dev", deadline=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "dev"))
