"""Hypothesis profiles for the property tests (tests/test_bad_inputs.py).

- ``default``: fresh examples on every run, so local runs keep searching for inputs that break
  the env (this is how the overflow of a tiny ``motor_no_load_speed`` was found, 1fb3828);
- ``ci`` (``HYPOTHESIS_PROFILE=ci``, which ``.ci/run`` sets): the same examples on every run
  and no example database, so whether a commit lands is not decided by a lucky draw.
"""

import os

from hypothesis import settings

settings.register_profile("ci", derandomize=True, database=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "default"))
