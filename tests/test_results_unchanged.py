"""Optimizations must not change results: the paper's runs against the stored reference rows."""

import numpy as np
import pandas as pd

from tests.make_reference_runs import OUT, sampled_rows
from cosim.master import COLUMNS


def test_paper_runs_equal_the_reference(fmu_path):
    """Every 50th row of the eight runs in ME and CS, within 1e-12 (relative, absolute near 0)."""
    reference = pd.read_csv(OUT)
    current = pd.DataFrame(list(sampled_rows(fmu_path)), columns=("run",) + COLUMNS)
    assert list(current["run"]) == list(reference["run"])
    for column in COLUMNS:
        np.testing.assert_allclose(current[column].to_numpy(), reference[column].to_numpy(), rtol=1e-12, atol=1e-12,
                                   err_msg=column)
