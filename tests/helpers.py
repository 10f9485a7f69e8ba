"""Shared tolerances and small builders for the tests."""

from __future__ import annotations

import numpy as np

#: Absolute tolerance for quantities that should agree to floating-point noise.
EXACT = 1e-9


def assert_close(actual, expected, atol: float = EXACT, rtol: float = 0.0) -> None:
    """np.testing.assert_allclose with the project's default tolerance."""
    np.testing.assert_allclose(np.asarray(actual), np.asarray(expected), atol=atol, rtol=rtol)
