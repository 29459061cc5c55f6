"""The Hypothesis profile of tests/conftest.py follows the CI environment variable."""

import os

from hypothesis import settings


def test_the_profile_follows_the_ci_variable():
    # Under CI every run draws the same examples (derandomized, no database), so a red
    # build is reproducible; locally each run draws new ones.
    if os.environ.get("HYPOTHESIS_PROFILE"):
        return
    ci = os.environ.get("CI", "").strip().lower() not in ("", "0", "false", "no")
    assert settings.default.derandomize is ci
    assert (settings.default.database is None) is ci
    assert settings.default.deadline is None and settings.default.print_blob
