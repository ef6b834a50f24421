"""Suite-wide settings: the property tests' examples.

The default run (``./scripts/test``, and so CI) draws hypothesis examples from a fixed seed per
test: its result is a function of the commit, not of a dice roll at CI time. Fresh examples are
one flag away, and a counterexample found that way belongs in the test as an ``@example``:

    ./scripts/test --hypothesis-profile=explore tests/property
"""

from __future__ import annotations

from hypothesis import settings

settings.register_profile("repeatable", derandomize=True, database=None, print_blob=True)
settings.register_profile("explore", print_blob=True)  # random examples, failures replayed from .hypothesis/
settings.load_profile("repeatable")  # pytest's --hypothesis-profile, read after this file, overrides it
