"""The order the runtime tries a model's hypotheses in (D84, D86): its logits, or with a learned cost per
hypothesis, those it gives at least MODE_MIN_PROB cheapest first."""

import numpy as np

from planner.dt.card import MODE_MIN_PROB, hypothesis_order


def test_without_costs_the_logits_order_every_hypothesis():
    assert hypothesis_order(np.array([0.0, 3.0, -9.0, 1.0])).tolist() == [1, 3, 0, 2]


def test_with_costs_the_likely_hypotheses_fly_cheapest_first():
    logits = np.array([3.0, 2.0, 0.0])  # probabilities 0.71, 0.26, 0.04
    assert hypothesis_order(logits, np.array([0.6, 0.1, 0.0])).tolist() == [1, 0]  # the unlikely one is left out
    assert hypothesis_order(logits, np.array([0.1, 0.6, 0.0])).tolist() == [0, 1]
    even = np.zeros(3)  # every one likely enough
    assert hypothesis_order(even, np.array([0.5, 0.2, 0.3])).tolist() == [1, 2, 0]


def test_the_likeliest_hypothesis_is_always_offered():
    logits = np.array([0.0, 1.0])
    p = np.exp(logits) / np.exp(logits).sum()
    assert p.min() >= MODE_MIN_PROB  # both likely: cheapest first
    assert hypothesis_order(logits, np.array([0.0, 1.0])).tolist() == [0, 1]
    sharp = np.array([50.0, 0.0, 0.0])  # the others have no probability at all
    assert hypothesis_order(sharp, np.array([1.0, 0.0, 0.0])).tolist() == [0]
