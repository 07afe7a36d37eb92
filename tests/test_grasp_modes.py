import numpy as np
import pytest

from reflexviz.grasp import Phase, ReflexState, next_mode

N = np.array([[0.0, -1.0, 0.0], [0.0, 1.0, 0.0]])


def test_transitions():
    both, one = np.array([True, True]), np.array([True, False])
    assert next_mode(Phase.CLOSING, one, np.nan, 0.1) is Phase.CLOSING
    assert next_mode(Phase.CLOSING, both, 0.5, 0.1) is Phase.ADJUSTING
    assert next_mode(Phase.ADJUSTING, both, 0.5, 0.1) is Phase.ADJUSTING
    assert next_mode(Phase.ADJUSTING, one, 0.5, 0.1) is Phase.CLOSING
    assert next_mode(Phase.ADJUSTING, both, 0.05, 0.1) is Phase.STABLE
    assert next_mode(Phase.CLOSING, both, 0.05, 0.1) is Phase.STABLE
    assert next_mode(Phase.STABLE, one, 0.5, 0.1) is Phase.STABLE


def test_contact_loss_keeps_last_normals():
    s = ReflexState.initial(2)
    assert s.mode is Phase.CLOSING and np.all(np.isnan(s.retained_normals))
    s = s.update([True, False], np.vstack([N[0], [np.nan] * 3]), np.nan, 0.1)
    np.testing.assert_array_equal(s.retained_normals[0], N[0])
    assert np.all(np.isnan(s.retained_normals[1]))
    s = s.update([True, True], N, 0.4, 0.1)
    assert s.mode is Phase.ADJUSTING
    s = s.update([False, True], np.vstack([[np.nan] * 3, N[1]]), np.nan, 0.1)
    assert s.mode is Phase.CLOSING
    np.testing.assert_array_equal(s.retained_normals, N)
    s = s.update([True, True], N, 0.01, 0.1)
    assert s.mode is Phase.STABLE


def test_bad_samples_raise():
    s = ReflexState.initial(2)
    with pytest.raises(ValueError, match="shape"):
        s.update([True], N, 0.1, 0.1)
    with pytest.raises(ValueError, match="non-finite normal"):
        s.update([True, True], np.full((2, 3), np.nan), 0.1, 0.1)
    with pytest.raises(ValueError, match="finite"):
        next_mode(Phase.ADJUSTING, np.array([True, True]), np.nan, 0.1)
