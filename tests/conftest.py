"""Shared test configuration: hypothesis profiles.

- ``ci``: hypothesis loads its built-in ``ci`` profile when ``CI=true`` (derandomised, no
  example database); ours builds on it with a bounded example count and no deadline (the
  machine is shared and noisy).
- ``dev`` (default locally): the same bounded count, random seed, example database.
- ``discovery``: many more examples, for ``pytest -m properties --hypothesis-profile=discovery``;
  ``discovery-1k``: the same with 1,000 examples per property.
"""

import os

from hypothesis import HealthCheck, settings

settings.register_profile("ci", parent=settings.get_profile("ci"), max_examples=50,
                          deadline=None, suppress_health_check=[HealthCheck.too_slow])
settings.register_profile("dev", max_examples=50, deadline=None,
                          suppress_health_check=[HealthCheck.too_slow])
settings.register_profile("discovery", max_examples=2000, deadline=None,
                          suppress_health_check=[HealthCheck.too_slow])
settings.register_profile("discovery-1k", max_examples=1000, deadline=None,
                          suppress_health_check=[HealthCheck.too_slow])
settings.load_profile("ci" if os.environ.get("CI") else os.environ.get("HYPOTHESIS_PROFILE", "dev"))


# -- the property suite (issue 7): marker and example counts --------------------------------
def pytest_terminal_summary(terminalreporter):
    import sys

    mod = sys.modules.get("property_budget")
    counts = dict(getattr(mod, "PROPERTY_EXAMPLES", {}))
    if counts:
        terminalreporter.write_sep("-", "property examples run")
        for k in sorted(counts):
            terminalreporter.write_line(f"{k}: {counts[k]}")
