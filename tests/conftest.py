"""Test-wide setup.

- matplotlib's non-interactive Agg backend, so plotting tests never open windows.
- Hypothesis imports ``hypothesis.extra._patching`` (and with it libcst) only when a property test
  fails; libcst then emits a DeprecationWarning (mypy_extensions.TypedDict), which the
  ``filterwarnings = error`` setting turns into a pytest INTERNALERROR that hides the real failure.
  Importing it here once, with that warning silenced, keeps failure reports readable.
- ``MECHLOSS_COMPILED=0``: models run in CasADi's VM unless a test asks for ``compiled=True``
  (tests/test_compiled.py), so the suite does not compile one library per engine variant.
"""

import contextlib
import os
import warnings

import matplotlib

matplotlib.use("Agg")
os.environ["MECHLOSS_COMPILED"] = "0"

# without libcst hypothesis skips the patch suggestion itself
with warnings.catch_warnings(), contextlib.suppress(ImportError):
    warnings.simplefilter("ignore", DeprecationWarning)
    import hypothesis.extra._patching  # noqa: F401
