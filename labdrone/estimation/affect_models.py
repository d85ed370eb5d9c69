"""The evidence models of the student's affect (thesis §4.6.1, eq. 4.12-4.20), one function each.

Frame (§4.6): Ω = {flow H1, bored/distracted H2, frustrated H3, confused H4, delighted H5}; the
masks are `FLOW`, `BORED`, `FRUSTRATED`, `CONFUSED`, `DELIGHTED` on `AFFECT_FRAME`. Every function
takes already-filtered signals (window means, held detections) and an `AffectConfig`, and returns
a `MassFunction`; the stateful part (windows, holds, events) is `labdrone.estimation.affect`.

Where the printed equations are inconsistent we take the reading that makes sense (each listed in
docs/thesis.md):

- eq. 4.12: F thresholds |Ψ_mean| but is printed as Ψ_mean itself, which makes m(H2) negative
  when the student looks to the other side: F uses |Ψ_mean|.
- eq. 4.16, looking up (Θ_mean < Θ_Thresh): printed, flow keeps 1 − γ − γ/2 even with the head
  fully up, so looking up could never say "bored" as the text and Table 4.2 do. We drain flow
  linearly, m(facing) = (1 − γ)(1 + r), keeping the printed m(Ω) = γ + (γ/2) r, with
  r = (P − Θ_Thresh) / (Θ_max + Θ_Thresh) ∈ [−1, 0] (the distance from Θ_Thresh to the clip
  −Θ_max; the printed denominator Θ_max − Θ_Thresh is the looking-down one and equals ours only
  for Θ_Thresh = 0).
- eq. 4.16, looking down: only m(Ω) is printed; the text says the flow mass decreases as m(Ω)
  grows, so m(facing) = 1 − m(Ω).
- eq. 4.17: the ratio V is printed with the raw speeds, not the saturated S(V); with the raw
  speeds m(Ω) = 1 − V goes negative: V uses S(V_t), S(V_r).
- eq. 4.13 / 4.16: the "looking at the screen" mass goes to ``config.facing_states`` (flow alone
  in the thesis; by default every state but bored/distracted), see `AffectConfig`.
"""

from __future__ import annotations

import math

import numpy as np

from labdrone.lab.affect import AFFECT_STATES, AffectConfig, SessionEvidenceConfig

from .evidence import Frame, MassFunction

__all__ = [
    "AFFECT_FRAME",
    "FLOW",
    "BORED",
    "FRUSTRATED",
    "CONFUSED",
    "DELIGHTED",
    "ACTIVE",
    "facing_mask",
    "yaw_saturation",
    "yaw_mass",
    "pitch_mass",
    "speed_ratio",
    "speed_mass",
    "au4_mass",
    "smile_mass",
    "absent_expression_mass",
    "no_face_mass",
    "fast_wrong_mass",
    "failures_mass",
    "idle_mass",
    "quiet_session_mass",
]

AFFECT_FRAME = Frame(AFFECT_STATES)
FLOW, BORED, FRUSTRATED, CONFUSED, DELIGHTED = AFFECT_FRAME.singletons()
ACTIVE = FRUSTRATED | CONFUSED | DELIGHTED
"""H3 ∪ H4 ∪ H5: the states of a head that keeps moving (eq. 4.18)."""
_OMEGA = AFFECT_FRAME.omega


def _mass(parts: dict[int, float]) -> MassFunction:
    """A mass function from {mask: mass}, summing equal masks (the facing set may be Ω's part)."""
    a = np.zeros(AFFECT_FRAME.size)
    for k, v in parts.items():
        a[k] += v
    return MassFunction.from_array(AFFECT_FRAME, a)


def facing_mask(config: AffectConfig) -> int:
    """The set the pose evidences give their "looking at the screen" mass to."""
    return AFFECT_FRAME.mask(config.facing_states)


def yaw_saturation(psi_mean: float, config: AffectConfig) -> float:
    """F(Ψ_mean) of eq. 4.12 (rad): 0 below Ψ_min, |Ψ_mean| up to Ψ_max, Ψ_max above."""
    a = abs(psi_mean)
    if a < config.psi_min:
        return 0.0
    return min(a, config.psi_max)


def yaw_mass(psi_mean: float, config: AffectConfig) -> MassFunction:
    """The mean-yaw evidence, eq. 4.13.

    m(facing) = (1 − γ)(1 − F/Ψ_max), m(H2) = (1 − γ) F/Ψ_max, m(Ω) = γ, with F = `yaw_saturation`.

    Parameters
    ----------
    psi_mean
        Mean head yaw over the window (rad; 0 = facing the screen, either sign).
    """
    g = config.yaw_gamma
    f = yaw_saturation(psi_mean, config) / config.psi_max
    return _mass({facing_mask(config): (1.0 - g) * (1.0 - f), BORED: (1.0 - g) * f, _OMEGA: g})


def pitch_mass(theta_mean: float, config: AffectConfig) -> MassFunction:
    """The mean-pitch evidence, eq. 4.14-4.16 (our reading of the looking-up branch, module doc).

    P = clip(Θ_mean, −Θ_max, Θ_max). Looking up (Θ_mean < Θ_Thresh): r = (P − Θ_Thresh) /
    (Θ_max + Θ_Thresh) ∈ [−1, 0), m(Ω) = max(γ + (γ/2) r, 0), m(facing) = max((1 − γ)(1 + r), 0),
    m(H2) = 1 − m(Ω) − m(facing). Otherwise: r = (P − Θ_Thresh) / (Θ_max − Θ_Thresh) ∈ [0, 1],
    m(Ω) = min(γ + (γ/4) r, 1), m(facing) = 1 − m(Ω).

    Parameters
    ----------
    theta_mean
        Mean head pitch over the window (rad; positive looking down, negative looking up).
    """
    g = config.pitch_gamma
    t_max, t_th = config.theta_max, config.theta_thresh
    p = min(max(theta_mean, -t_max), t_max)
    face = facing_mask(config)
    if theta_mean < t_th:
        r = (p - t_th) / (t_max + t_th)
        m_omega = max(g + 0.5 * g * r, 0.0)
        m_face = max((1.0 - g) * (1.0 + r), 0.0)
        return _mass({face: m_face, BORED: max(1.0 - m_omega - m_face, 0.0), _OMEGA: m_omega})
    r = (p - t_th) / (t_max - t_th)
    m_omega = min(g + 0.25 * g * r, 1.0)
    return _mass({face: 1.0 - m_omega, _OMEGA: m_omega})


def speed_ratio(vt_mean: float, vr_mean: float, config: AffectConfig) -> float:
    """V of eq. 4.17: max(S(V_t)/V_t,max, S(V_r)/V_r,max) ∈ [0, 1], S saturating each speed."""
    s_t = min(max(vt_mean, 0.0), config.vt_max)
    s_r = min(max(vr_mean, 0.0), config.vr_max)
    return max(s_t / config.vt_max, s_r / config.vr_max)


def speed_mass(vt_mean: float, vr_mean: float, config: AffectConfig) -> MassFunction:
    """The head-speed evidence, eq. 4.18: m(H3 ∪ H4 ∪ H5) = V, m(Ω) = 1 − V.

    Parameters
    ----------
    vt_mean, vr_mean
        Mean head translation (m/s) and rotation (rad/s) speed over the window.
    """
    v = speed_ratio(vt_mean, vr_mean, config)
    return _mass({ACTIVE: v, _OMEGA: 1.0 - v})


def au4_mass(active: bool, config: AffectConfig) -> MassFunction:
    """The lowered-brow evidence, eq. 4.19: m(H4) = 1 − γ, m(Ω) = γ while held; vacuous otherwise."""
    return MassFunction.simple(AFFECT_FRAME, CONFUSED, 1.0 - config.au4_gamma if active else 0.0)


def smile_mass(active: bool, config: AffectConfig) -> MassFunction:
    """The smile evidence, eq. 4.20: m(H5) = 1 − γ, m(Ω) = γ while held; vacuous otherwise."""
    return MassFunction.simple(AFFECT_FRAME, DELIGHTED, 1.0 - config.smile_gamma if active else 0.0)


def absent_expression_mass(state: int, seen_without: bool, config: AffectConfig) -> MassFunction:
    """A face seen without the expression of ``state``: m(Ω \\ state) = 1 − γ_absent (ours).

    Vacuous when the face is not seen or the expression is held, and when
    ``expression_absent_gamma`` is 1 (the thesis: an absent smile says nothing).
    """
    return MassFunction.simple(AFFECT_FRAME, _OMEGA & ~state,
                               1.0 - config.expression_absent_gamma if seen_without else 0.0)


def no_face_mass(no_face_s: float, config: AffectConfig) -> MassFunction:
    """No face for at least ``no_face_s`` seconds: m(H2) = 1 − γ_no_face (ours); else vacuous."""
    away = no_face_s >= config.no_face_s and no_face_s > 0.0
    return MassFunction.simple(AFFECT_FRAME, BORED, 1.0 - config.no_face_gamma if away else 0.0)


def _ramp(x: float) -> float:
    return 0.0 if math.isnan(x) else min(max(x, 0.0), 1.0)


def fast_wrong_mass(n_fast_wrong: int, config: SessionEvidenceConfig) -> MassFunction:
    """Fast wrong answers in the window: m(H3) = (1 − γ) min(n / fast_wrong_count, 1) (ours)."""
    return MassFunction.simple(AFFECT_FRAME, FRUSTRATED,
                               (1.0 - config.gamma) * _ramp(n_fast_wrong / config.fast_wrong_count))


def failures_mass(n_failures: int, config: SessionEvidenceConfig) -> MassFunction:
    """Consecutive failures: m(H3 ∪ H4) = (1 − γ) min(n / failures_count, 1) (ours)."""
    return MassFunction.simple(AFFECT_FRAME, FRUSTRATED | CONFUSED,
                               (1.0 - config.gamma) * _ramp(n_failures / config.failures_count))


def idle_mass(idle_s: float, config: SessionEvidenceConfig) -> MassFunction:
    """Idle time: m(H2) = (1 − γ) clip((idle − idle_min) / (idle_max − idle_min), 0, 1) (ours)."""
    x = (idle_s - config.idle_min_s) / (config.idle_max_s - config.idle_min_s)
    return MassFunction.simple(AFFECT_FRAME, BORED, (1.0 - config.gamma) * _ramp(x))


def quiet_session_mass(quiet: bool, config: SessionEvidenceConfig) -> MassFunction:
    """No sign of frustration in the session: m(Ω \\ {H3}) = 1 − quiet_gamma (ours); else vacuous."""
    return MassFunction.simple(AFFECT_FRAME, _OMEGA & ~FRUSTRATED, 1.0 - config.quiet_gamma if quiet else 0.0)
