"""Hypothesis profiles: CI runs the same examples every time; exploring draws new ones.

``ci`` (the default): derandomized, so a run on a fresh machine tests exactly the
examples that passed here (plus every explicit ``@example``). ``explore``: random
examples, as many as each test asks for, so new counterexamples can turn up; run it
before a release::

    BVCNAV_HYPOTHESIS_PROFILE=explore python -m pytest
"""

import os

from hypothesis import settings

settings.register_profile("ci", derandomize=True, print_blob=True)
settings.register_profile("explore", derandomize=False, print_blob=True)
settings.load_profile(os.environ.get("BVCNAV_HYPOTHESIS_PROFILE", "ci"))
