"""The active set's rule alone (pbrfit.fitting.active_set.next_round): which parameters are
held on their bounds for the next solve."""

import numpy as np

from pbrfit.fitting import BOUND_TOL, next_round

LO, HI = np.zeros(3), np.ones(3)


def test_a_parameter_pushed_out_of_its_box_is_fixed_on_the_bound_and_clipped():
    p = np.array([0.5, 1.2, -0.3])
    turn = next_round(p, np.zeros(3), np.zeros(3, bool), LO, HI)
    assert not turn.stable
    assert turn.fixed.tolist() == [False, True, True]
    assert turn.p.tolist() == [0.5, 1.0, 0.0]


def test_rounding_past_a_bound_is_no_reason_for_another_round():
    p = np.array([0.5, 1.0 + BOUND_TOL / 2, -BOUND_TOL / 2])
    assert next_round(p, np.full(3, 1e-9), np.zeros(3, bool), LO, HI).stable


def test_a_fixed_parameter_whose_gradient_pulls_it_inside_is_released():
    # the cost falls as the parameter on the upper bound decreases: gradient > 0 there
    p = np.array([0.5, 1.0, 0.3])
    grad = np.array([1e-6, 1e-2, -1e-6])
    turn = next_round(p, grad, np.array([False, True, False]), LO, HI)
    assert not turn.stable and turn.fixed.tolist() == [False, False, False]


def test_a_pull_no_stronger_than_the_free_parameters_rounding_keeps_the_set():
    p = np.array([0.5, 1.0, 0.3])
    grad = np.array([1e-3, 5e-3, -1e-3])        # 5x the free ones': within RELEASE_FACTOR
    assert next_round(p, grad, np.array([False, True, False]), LO, HI).stable


def test_a_fixed_parameter_pushed_further_out_stays_fixed():
    p = np.array([0.5, 0.0, 0.3])
    grad = np.array([1e-6, 1.0, 1e-6])           # the cost falls as it goes below 0: stays
    assert next_round(p, grad, np.array([False, True, False]), LO, HI).stable
