"""One PID loop with the derivative on the measured rate and an anti-windup integral.

``u = factor * (kp e - kd v) + ki I``, clipped to ``[output_min, output_max]``, where ``e`` is the
error (setpoint minus estimate), ``v`` the estimated rate of the controlled quantity (velocity,
yaw rate) and ``I`` the integral of ``factor * e``. The D term on ``-v`` equals ``kd de/dt`` for a fixed
setpoint without the derivative kick of a setpoint change, and without differentiating a noisy
pose (tum_ardrone ``DroneController::calcControl``).

The gain ``factor`` (lost localisation, map-scale error) scales P and D and the rate at which the
integral grows, not the integral already learnt: ``I`` holds the steady bias (a draught, a trim
error), which does not shrink because the pose got worse, and scaling it would make the output
jump each time the factor changes. Integrating ``factor * e`` makes the loop at any factor
``factor * (kp + ki/s + kd s)`` (`loop_analysis`): at x0.375 an unscaled integral rate would have
put its zero beside the lowered crossover and cost the travel x/y loop 16 deg of phase (PM 42 deg
with no delay instead of 58 deg).

Anti-windup (tum's ``i_term_increase`` plus conditional integration):

- the integral's contribution ``ki I`` is clamped to ``+-integral_limit``;
- when the error has the sign opposite to ``I``, ``I`` decays ``unwind_rate`` times faster and
  stops at 0 instead of crossing it;
- a step whose output is saturated does not let ``I`` grow in the saturating direction
  (conditional integration);
- the first time the error changes sign after a reset (the first crossing of a new target),
  ``I`` is reset: what it had accumulated on the way is overshoot, not a bias;
- steps with ``dt <= 0`` or ``dt > max_dt`` (a gap: hover, stale state) do not integrate, nor do
  errors outside ``integral_zone`` (integral separation: no windup on a long approach).
"""

from __future__ import annotations

from dataclasses import dataclass

from labdrone.autopilot.checks import check_finite, check_positive
from labdrone.autopilot.gains import AxisGains

__all__ = ["PidTerms", "PidAxis"]


@dataclass(frozen=True)
class PidTerms:
    """The parts of one loop's last output (normalised command units; ``factor`` applied to p and d).

    Attributes
    ----------
    p, i, d : float
        Proportional, integral and derivative contributions.
    output : float
        The command after clipping.
    saturated : bool
        True when the unclipped sum was outside the output limits.
    """

    p: float
    i: float
    d: float
    output: float
    saturated: bool


class PidAxis:
    """A stateful PID loop over one axis.

    Parameters
    ----------
    gains : AxisGains
        Gains and limits.
    unwind_rate : float
        Decay factor of the integral when the error opposes it (tum: 2.5).
    max_dt : float
        Longest step (s) still integrated; longer ones are treated as a gap.
    negative_scale : float
        Factor on a negative sum before clipping (the z loop passes ``1 / descend_gain`` to invert
        the model's doubled descent gain, so the loop sees one linear plant both ways).
    """

    def __init__(
        self, gains: AxisGains, *, unwind_rate: float = 2.5, max_dt: float = 0.25, negative_scale: float = 1.0
    ) -> None:
        check_positive("PidAxis: negative_scale", negative_scale)
        self.gains = gains
        self.unwind_rate = float(unwind_rate)
        self.max_dt = float(max_dt)
        self.negative_scale = float(negative_scale)
        self._integral = 0.0
        self._last_error: float | None = None
        self._crossed = False
        self.last = PidTerms(0.0, 0.0, 0.0, 0.0, False)

    @property
    def integral(self) -> float:
        """The integrated error ``I`` (m s or rad s), each step weighted by its gain factor."""
        return self._integral

    def set_gains(self, gains: AxisGains, *, unwind_rate: float | None = None) -> None:
        """New gains; the integrated error is kept, clamped to the new integral limit."""
        self.gains = gains
        if unwind_rate is not None:
            self.unwind_rate = float(unwind_rate)
        if gains.ki > 0.0:
            cap = gains.integral_limit / gains.ki
            self._integral = min(cap, max(-cap, self._integral))
        else:
            self._integral = 0.0

    def reset(self) -> None:
        """Forget the integral and the crossing state (a new target)."""
        self._integral = 0.0
        self._last_error = None
        self._crossed = False
        self.last = PidTerms(0.0, 0.0, 0.0, 0.0, False)

    def _integrate(self, error: float, dt: float, factor: float) -> None:
        g = self.gains
        if g.ki <= 0.0 or dt <= 0.0 or dt > self.max_dt or abs(error) >= g.integral_zone:
            return
        inc = factor * error * dt
        if self._integral > 0.0 and error < 0.0:
            self._integral = max(0.0, self._integral + self.unwind_rate * inc)
        elif self._integral < 0.0 and error > 0.0:
            self._integral = min(0.0, self._integral + self.unwind_rate * inc)
        else:
            self._integral += inc
        cap = g.integral_limit / g.ki
        self._integral = min(cap, max(-cap, self._integral))

    def _output(self, e: float, v: float, factor: float) -> PidTerms:
        g = self.gains
        p = factor * g.kp * e
        i = g.ki * self._integral  # not scaled: the learnt bias stays, the output stays continuous
        d = -factor * g.kd * v
        raw = p + i + d
        if raw < 0.0:
            raw *= self.negative_scale
        out = min(g.output_max, max(g.output_min, raw))
        return PidTerms(p, i, d, out, out != raw)

    def update(self, error: float, rate: float, dt: float, *, factor: float = 1.0) -> float:
        """The command for this step.

        Parameters
        ----------
        error : float
            Setpoint minus estimate (m, or rad already wrapped for yaw).
        rate : float
            Estimated rate of the controlled quantity (m/s, rad/s), same axis and frame as ``error``.
        dt : float
            Time since the previous update (s); 0 on the first one.
        factor : float
            Gain factor in (0, 1] (lost localisation, map-scale error) on the P and D terms and on
            the integral's growth.
        """
        e = check_finite("PidAxis.update: error", error)
        v = check_finite("PidAxis.update: rate", rate)
        if self._last_error is not None and not self._crossed and self._last_error * e < 0.0:
            self._crossed = True
            self._integral = 0.0
        self._last_error = e
        before = self._integral
        self._integrate(e, dt, factor)
        terms = self._output(e, v, factor)
        if terms.saturated and abs(self._integral) > abs(before) and self._integral * terms.output > 0.0:
            # conditional integration: never wind further into a saturated output
            self._integral = before
            terms = self._output(e, v, factor)
        self.last = terms
        return terms.output
