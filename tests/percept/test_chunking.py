import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from percept.chunking import chunk, chunk_end_times, n_chunks


def test_paper_episode_gives_44_chunks_of_1650_values():
    obs = np.random.default_rng(0).normal(size=(2, 2200, 33))
    c = chunk(obs, 50)
    assert c.shape == (2, 44, 1650)
    # Chunk lam is samples lam*K .. (lam+1)*K-1 concatenated, sample-major (eq. 9).
    np.testing.assert_array_equal(c[1, 3, :33], obs[1, 150])
    np.testing.assert_array_equal(c[1, 3, 33:66], obs[1, 151])
    np.testing.assert_array_equal(c[1, 3, -33:], obs[1, 199])


@given(st.integers(1, 60), st.integers(1, 12))
def test_chunks_hold_every_sample_in_order_and_pad_with_the_last(steps, k):
    obs = np.arange(steps * 2, dtype=float).reshape(steps, 2)
    c = chunk(obs, k)
    assert c.shape == (n_chunks(steps, k), 2 * k) == (-(-steps // k), 2 * k)
    flat = c.reshape(-1, 2)
    np.testing.assert_array_equal(flat[:steps], obs)
    assert np.all(flat[steps:] == obs[-1])
    assert chunk_end_times(steps, k, dt=1.0)[-1] == steps


@pytest.mark.parametrize("bad", [0, -3, 2.5, True])
def test_bad_chunk_size_is_refused(bad):
    with pytest.raises(ValueError, match="chunk size K"):
        chunk(np.zeros((10, 3)), bad)


def test_bad_obs_shape_is_refused():
    with pytest.raises(ValueError, match=r"\(\.\.\., T, D\)"):
        chunk(np.zeros(10), 5)
