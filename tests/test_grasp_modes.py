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


def test_a_debounce_rides_out_a_short_contact_loss_while_adjusting():
    lost = np.vstack([N[0], [np.nan] * 3])
    s = ReflexState.initial(2).update([True, True], N, 0.4, 0.1, now=0.0, debounce=0.02)
    assert s.mode is Phase.ADJUSTING and not s.holding
    for now in (0.005, 0.010, 0.015, 0.020, 0.025):  # lost at 5 ms: held while lost for 0 to 15 ms
        s = s.update([True, False], lost, np.nan, 0.1, now=now, debounce=0.02)
        assert (s.mode, s.holding) == ((Phase.ADJUSTING, True) if now < 0.025 else (Phase.CLOSING, False)), now
    s = s.update([True, True], N, 0.4, 0.1, now=0.030, debounce=0.02)
    s = s.update([True, False], lost, np.nan, 0.1, now=0.035, debounce=0.02)
    s = s.update([True, True], N, 0.4, 0.1, now=0.040, debounce=0.02)  # back in time: the loss is forgotten
    assert s.mode is Phase.ADJUSTING and not s.holding
    s = s.update([True, False], lost, np.nan, 0.1, now=0.045, debounce=0.02)
    assert s.holding and s.lost_at == 0.045
    # Never stable on a held contact, and no debounce while closing: the paper's rule there.
    assert s.update([True, False], lost, 0.0, 0.1, now=0.050, debounce=0.02).mode is Phase.ADJUSTING
    assert ReflexState.initial(2).update([True, False], lost, np.nan, 0.1, now=0.0, debounce=1.0).mode is Phase.CLOSING
    # A debounce of 0 is the paper's rule: back to closing on the first tick without contact.
    s = ReflexState.initial(2).update([True, True], N, 0.4, 0.1).update([True, False], lost, np.nan, 0.1, now=0.005)
    assert s.mode is Phase.CLOSING
    assert next_mode(Phase.ADJUSTING, np.array([True, False]), np.nan, 0.1, lost_for=0.01, debounce=0.02) is Phase.ADJUSTING


def test_a_dwell_asks_the_stable_condition_to_hold_before_stable():
    s = ReflexState.initial(2).update([True, True], N, 0.4, 0.1, now=0.0, dwell=0.01)
    s = s.update([True, True], N, 0.05, 0.1, now=0.005, dwell=0.01)
    assert s.mode is Phase.ADJUSTING and s.stable_since == 0.005
    s = s.update([True, True], N, 0.2, 0.1, now=0.010, dwell=0.01)  # one sample above: start again
    assert s.mode is Phase.ADJUSTING and np.isnan(s.stable_since)
    for now in (0.015, 0.020):
        s = s.update([True, True], N, 0.05, 0.1, now=now, dwell=0.01)
        assert s.mode is Phase.ADJUSTING
    assert s.update([True, True], N, 0.05, 0.1, now=0.025, dwell=0.01).mode is Phase.STABLE
    lost = s.update([True, False], np.vstack([N[0], [np.nan] * 3]), np.nan, 0.1, now=0.025, dwell=0.01)
    assert lost.mode is Phase.CLOSING and np.isnan(lost.stable_since)  # a loss ends the dwell
    # A dwell of 0 is the paper's rule: stable on the first sample below the threshold, closing or not.
    assert ReflexState.initial(2).update([True, True], N, 0.05, 0.1, now=0.0).mode is Phase.STABLE
