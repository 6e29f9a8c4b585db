"""The property suite's example budget, shared by every ``-m properties`` module.

``examples(n)`` gives n examples under the ``ci`` and ``dev`` profiles (tests/conftest.py) and
the profile's own, larger count under ``--hypothesis-profile=discovery``. ``count(name)``
records one example of a property; conftest prints the totals at the end of the run.
"""

from __future__ import annotations

from hypothesis import HealthCheck, settings

#: examples run per property in this session (printed by conftest's terminal summary)
PROPERTY_EXAMPLES: dict[str, int] = {}


def examples(n: int):
    """n examples in ci/dev; the profile's (larger) count in discovery."""
    d = settings.default.max_examples
    return settings(max_examples=d if d >= 1000 else n, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


def count(name: str) -> None:
    PROPERTY_EXAMPLES[name] = PROPERTY_EXAMPLES.get(name, 0) + 1
