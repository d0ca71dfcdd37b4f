"""The shared integer check behind the constructors' settings (TDM, planner, graph, VAE
wrapper): whole numbers pass, NaN, inf, fractions, strings and bools do not."""

from __future__ import annotations

import numpy as np
import pytest

from sb3_ptp.common.validation import is_whole_number


@pytest.mark.parametrize("value", [0, 3, -2, 3.0, np.int64(5), np.float32(4.0)])
def test_whole_numbers_pass(value: object) -> None:
    assert is_whole_number(value)


@pytest.mark.parametrize(
    "value", [2.5, float("nan"), float("inf"), -float("inf"), "3", None, True, False, [3]]
)
def test_anything_else_fails(value: object) -> None:
    assert not is_whole_number(value)
