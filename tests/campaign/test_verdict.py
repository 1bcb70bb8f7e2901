"""Campaign verdicts: PASS, FAIL or INCONCLUSIVE from the Wilson interval, and the samples that decide."""
from __future__ import annotations

import pytest

from star_twin.campaign.verdict import (FAIL, INCONCLUSIVE, PASS, combine, samples_to_decide, verdict,
                                        wilson_rate)


def test_four_passes_of_four_are_inconclusive_against_80_percent():
    """Issue 25: a 4-sample sweep said PASS with its interval's lower end at 51 % < 80 %."""
    assert verdict(4, 4, 0.8) == INCONCLUSIVE
    n = samples_to_decide(4, 4, 0.8)
    # all passing: lower end N / (N + z^2) >= 0.8 from N = 16 (15: 79.6 %)
    assert n == 16
    assert wilson_rate(1.0, 16)[0] >= 0.8 > wilson_rate(1.0, 15)[0]
    assert verdict(16, 16, 0.8) == PASS and samples_to_decide(16, 16, 0.8) == 16


@pytest.mark.parametrize("k,n,p_min", [(4, 5, 0.6), (45, 50, 0.8), (1, 6, 0.5), (30, 40, 0.7)])
def test_samples_to_decide_is_the_first_size_that_decides_at_the_same_rate(k, n, p_min):
    assert verdict(k, n, p_min) == INCONCLUSIVE
    N = samples_to_decide(k, n, p_min)
    p = k / n
    decided = (lambda m: wilson_rate(p, m)[0] >= p_min) if p > p_min else (lambda m: wilson_rate(p, m)[1] < p_min)
    assert N > n and decided(N) and not decided(N - 1)


def test_fail_needs_the_upper_end_below_the_minimum():
    assert verdict(0, 2, 0.5) == INCONCLUSIVE         # upper end 66 %
    assert verdict(0, 4, 0.5) == FAIL                 # upper end 49 %
    assert samples_to_decide(0, 2, 0.5) == 4
    assert verdict(0, 0, 0.5) == INCONCLUSIVE and samples_to_decide(0, 0, 0.5) is None
    assert samples_to_decide(1, 2, 0.5) is None       # the rate sits on the minimum
    assert verdict(3, 3, 0.0) == PASS                 # no minimum: anything passes


def test_the_campaign_verdict_combines_its_envelopes():
    assert combine([PASS, INCONCLUSIVE, FAIL]) == FAIL
    assert combine([PASS, INCONCLUSIVE]) == INCONCLUSIVE
    assert combine([PASS, PASS]) == PASS
    assert combine([]) == INCONCLUSIVE                # nothing checked passes nothing
