"""The compiled writer of rounded arrays: np.round's values, bit for bit, as JSON."""

from __future__ import annotations

import numpy as np
import orjson
import pytest

from server.web.json_numbers import MAX_DECIMALS, rounded


def _read(a: np.ndarray, decimals: int) -> object:
    return orjson.loads(orjson.dumps(rounded(a, decimals)))


SPECIAL = [0.0, -0.0, 0.5e-5, -0.5e-5, 99.999995, 1e-300, -1e-300, 2.5, -2.5, 0.125, 7.0]


@pytest.mark.parametrize("decimals", range(MAX_DECIMALS + 1))
def test_values_are_np_round_bit_for_bit(decimals):
    rng = np.random.default_rng(decimals)
    x = np.concatenate([rng.uniform(-100, 100, 20_000), rng.normal(0, 1e-3, 5_000), SPECIAL])
    got = np.array(_read(x, decimals))
    want = np.round(x, decimals)
    np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(np.signbit(got), np.signbit(want))  # -0.0 stays -0.0


@pytest.mark.parametrize("shape", [(1,), (7,), (4, 3), (5, 1, 1), (3, 8, 3), (2, 1, 2, 2)])
def test_nested_lists_have_the_array_shape(shape):
    x = np.random.default_rng(1).uniform(-2, 2, shape)
    assert _read(x, 4) == np.round(x, 4).tolist()


def test_non_finite_numbers_are_null_as_orjson_writes_them():
    x = np.array([[1.0, np.nan], [np.inf, -np.inf]])
    assert _read(x, 3) == [[1.0, None], [None, None]]
    assert _read(x, 3) == orjson.loads(orjson.dumps(x, option=orjson.OPT_SERIALIZE_NUMPY))


def test_numbers_are_plain_decimals_without_trailing_zeros():
    x = np.array([1e-5, 1.5, 2.0, -0.25, 12.0625, 300.0])
    assert orjson.dumps(rounded(x, 5)) == b"[0.00001,1.5,2.0,-0.25,12.0625,300.0]"
    assert orjson.dumps(rounded(np.array([2.5, 3.5]), 0)) == b"[2.0,4.0]"  # half to even


def test_what_it_cannot_write_exactly_goes_to_orjson():
    for x in (np.array([1e12, 3.0]), np.zeros((0, 3)), np.array(2.5), np.array([np.pi])):
        decimals = 5 if x.ndim else 0
        assert _read(x, decimals) == np.round(x, decimals).tolist()


def test_decimals_out_of_range_are_refused():
    with pytest.raises(ValueError, match=r"decimals must be in 0\.\.9"):
        rounded(np.zeros(3), 10)
    with pytest.raises(ValueError, match=r"decimals must be in 0\.\.9"):
        rounded(np.zeros(3), -1)
