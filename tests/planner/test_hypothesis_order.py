"""The order the runtime tries a model's hypotheses in (D84, D86): its logits, or with a learned cost per
hypothesis, the probability its logits give each times 1 − its cost."""

import numpy as np

from planner.dt.card import hypothesis_order


def test_without_costs_the_logits_order_every_hypothesis():
    assert hypothesis_order(np.array([0.0, 3.0, -9.0, 1.0])).tolist() == [1, 3, 0, 2]


def test_with_costs_likely_and_clear_comes_first():
    logits = np.log(np.array([0.6, 0.3, 0.1]))
    assert hypothesis_order(logits, np.zeros(3)).tolist() == [0, 1, 2]  # all clear: the logits' order
    assert hypothesis_order(logits, np.array([0.6, 0.1, 0.0])).tolist() == [1, 0, 2]  # 0.24 < 0.27; 0.10
    assert hypothesis_order(logits, np.array([0.4, 0.1, 0.0])).tolist() == [0, 1, 2]  # 0.36 > 0.27
    assert hypothesis_order(logits, np.array([1.0, 1.0, 0.9])).tolist() == [2, 0, 1]  # the only one not touching


def test_every_hypothesis_is_offered():
    order = hypothesis_order(np.array([50.0, 0.0, -50.0]), np.array([0.0, 1.0, 0.0]))
    assert sorted(order.tolist()) == [0, 1, 2]
