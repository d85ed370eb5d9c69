"""The autopilot's one set of boundary checks: what they accept, and messages naming where/expected/got."""

from __future__ import annotations

import math

import pytest

from labdrone.autopilot import AxisGains, ReachCriteria
from labdrone.autopilot.checks import check_at_least, check_finite, check_nonnegative, check_positive
from labdrone.autopilot.loop_analysis import effective_delay


def test_checks_convert_and_refuse_with_where_expected_and_got():
    """Numbers come back as floats; NaN, inf, negatives, booleans and strings are refused by name."""
    assert check_finite("x", 3) == 3.0 and isinstance(check_finite("x", 3), float)
    assert check_nonnegative("e", math.inf, allow_inf=True) == math.inf
    with pytest.raises(ValueError, match=r"^x must be finite; got nan$"):
        check_finite("x", math.nan)
    with pytest.raises(ValueError, match=r"^k must be >= 1.0; got 0.5$"):
        check_at_least("k", 0.5, 1.0)
    with pytest.raises(ValueError, match=r"^d must be a positive finite number; got 0.0$"):
        check_positive("d", 0.0)
    with pytest.raises(ValueError, match=r"^e must be a finite number >= 0; got inf$"):
        check_nonnegative("e", math.inf)
    with pytest.raises(ValueError, match=r"^e must be a number >= 0 \(inf allowed\); got nan$"):
        check_nonnegative("e", math.nan, allow_inf=True)
    with pytest.raises(TypeError, match="must be a number; got True"):
        check_finite("flag", True)
    with pytest.raises(TypeError, match="must be a number; got str"):
        check_positive("rate", "fast")


def test_every_autopilot_module_refuses_through_the_same_checks():
    """Gains, reach criteria and the loop analysis give the checks' messages (one implementation)."""
    with pytest.raises(ValueError, match=r"AxisGains.kp must be >= 0.0; got -1.0"):
        AxisGains(kp=-1.0, ki=0.0, kd=0.0, integral_limit=0.0, output_min=-0.5, output_max=0.5)
    with pytest.raises(ValueError, match=r"ReachCriteria.stay_time must be a finite number >= 0; got -2.0"):
        ReachCriteria(stay_time=-2.0)
    with pytest.raises(ValueError, match=r"effective_delay: rate_hz \(or None\) must be a positive finite"):
        effective_delay(0.1, 0.0)
    assert effective_delay(0.1, 30.0) == pytest.approx(0.1 + 0.5 / 30.0, rel=1e-12)
