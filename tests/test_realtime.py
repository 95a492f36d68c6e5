"""Issue 16 (real time): start-up shortcuts and caches give the same values as the slow path."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import chi2  # the independent reference (the package avoids importing scipy.stats)

from magdrake.models.tracking.ekf import chi2_threshold


@pytest.mark.parametrize("p", [0.0, 0.5, 0.95, 0.999, 0.999999, 1.0])
@pytest.mark.parametrize("dof", [1, 2, 3, 7, 48, 75])
def test_chi2_threshold_equals_scipy_stats(p, dof):
    want = chi2.ppf(p, dof)
    got = chi2_threshold(p, dof)
    assert got == pytest.approx(want, rel=1e-14, abs=0.0) or (np.isinf(want) and np.isinf(got))


def test_chi2_threshold_edges():
    assert np.isnan(chi2_threshold(0.9, 0)) and np.isnan(chi2_threshold(1.5, 3))
