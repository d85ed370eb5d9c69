"""The 10-state EKF (thesis §3.4.1) on filterpy's ``ExtendedKalmanFilter``.

`DroneEkf` is a filterpy ``ExtendedKalmanFilter`` (``x``, ``P``, ``F``, ``Q``, ``y``, ``S``, ``K``
keep filterpy's names and meaning) whose state transition is the AR.Drone command model
(`model.predict_state`) and whose ``F``/``Q`` come from the analytic Jacobian
(`model.transition_jacobian`) and the continuous process noise (`model.process_noise`).
`DroneEkf.propagate` computes the same ``x = f(x, u)``, ``P = F P F' + Q`` as filterpy's
``predict`` but without its per-call copies of the prior (``x_prior``/``P_prior``): at 200 Hz
navdata, re-filtered after every delayed visual pose, that object overhead is a third of the step
(measured in benchmarks/bench_estimation.py). filterpy's ``predict``/``update`` still work on this
object (tests check both give the same numbers as `propagate`/`correct`).

Corrections go through `DroneEkf.correct` (Joseph form) or, for every measurement this filter
makes (a selection of state components), `DroneEkf.correct_selected` / `correct_scalar` (the same
update in the standard form, symmetrised: equal to the Joseph form for the optimal gain, checked
against filterpy's update in the tests) rather than filterpy's ``update``; plus what filterpy's
update lacks and this filter needs on every measurement:
Mahalanobis gating before the state is touched, wrapped angle residuals, and no ``deepcopy`` of
the measurement (filterpy deep-copies ``z`` on every update, which costs more than the
arithmetic at 200 Hz). ``x`` is a 1-D array (10,) here; filterpy's methods accept it.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter
from numpy.typing import NDArray
from scipy.linalg.lapack import dposv, dpotrs
from scipy.stats import chi2

from .model import (_EYE, _F_INDEX, _F_INDEX_NO_COMMAND, STATE_DIM, YAW, Command4, ProcessNoise,
                    ProcessNoiseBasis, _step, model_constants)
from .params import PredictionParams

__all__ = ["CorrectionResult", "DroneEkf", "gate_threshold"]

_TWO_PI = 2.0 * math.pi
_N_F = len(_F_INDEX)

def gate_threshold(dof: int, probability: float) -> float:
    """Squared Mahalanobis distance below which a ``dof``-dimensional innovation is accepted."""
    return float(chi2.ppf(probability, dof))


class CorrectionResult(NamedTuple):
    """Outcome of one `DroneEkf.correct` call (a NamedTuple: made at every update, 200 Hz).

    Attributes
    ----------
    accepted : bool
        False when the innovation was gated (the state was not changed).
    mahalanobis2 : float
        Squared Mahalanobis distance ``y' S^-1 y`` of the innovation.
    dof : int
        Dimension of the measurement.
    """

    accepted: bool
    mahalanobis2: float
    dof: int


# CorrectionResult(...) goes through namedtuple's Python-level __new__; the hot paths build the
# same tuple directly (half the cost; twice per navdata packet).
_tuple_new = tuple.__new__


class DroneEkf(ExtendedKalmanFilter):
    """10-state EKF: (x, y, z, vx, vy, vz, roll, pitch, yaw, yaw_rate), thesis eq. 3.1, SI and rad.

    Parameters
    ----------
    params : PredictionParams
        Command-model constants (thesis eq. 3.2-3.6).
    noise : ProcessNoise
        Process-noise spectral densities.
    gate_probability : float
        Probability mass of the chi-square gate (keyword-only); an innovation outside it is
        rejected as an outlier.
    """

    def __init__(self, *, params: PredictionParams | None = None, noise: ProcessNoise | None = None,
                 gate_probability: float = 0.9999) -> None:
        super().__init__(dim_x=STATE_DIM, dim_z=6)
        if not 0.0 < gate_probability < 1.0:
            raise ValueError(f"DroneEkf: gate_probability must be in (0, 1); got {gate_probability!r}")
        self.params = params or PredictionParams()
        self.noise = noise or ProcessNoise()
        self.x = np.zeros(STATE_DIM)
        self.P = np.eye(STATE_DIM)
        self._gates = tuple(gate_threshold(d, gate_probability) for d in range(1, STATE_DIM + 1))
        self._q_basis = ProcessNoiseBasis(self.noise)
        self._consts = model_constants(self.params)
        self._step_dt = 0.01

    def propagate(self, u: Command4 | None, dt: float) -> None:
        """Predict ``dt`` seconds ahead under command ``u`` (4 normalised floats, or None).

        ``F`` is the analytic Jacobian at the prior state, ``Q`` the discrete process noise.
        """
        if dt <= 0.0:
            return
        # model.predict_with_jacobian_fast, inlined (this runs ~300 times per second of flight)
        x_new, F_values = _step(self.x.tolist(), u, dt, self._consts, True)
        F = _EYE.copy()
        F.flat[_F_INDEX if len(F_values) == _N_F else _F_INDEX_NO_COMMAND] = F_values
        self.x = np.array(x_new)
        self.F = F
        self._step_dt = dt
        self.Q = Q = self._q_basis(dt)
        # P = F P F' + Q  (filterpy's predict, without the prior copies)
        P = F.dot(self.P).dot(F.T)
        P += Q
        self.P = P

    def predict(self, u=None) -> None:
        """filterpy's ``predict(u)``: one `propagate` step of the last step length (filterpy's own
        would apply the linear ``x = F x + B u``, which is not this model)."""
        self.propagate(u, self._step_dt)

    def correct(self, z: NDArray[np.float64], hx: NDArray[np.float64], H: NDArray[np.float64],
                R: NDArray[np.float64], *, angle_rows: tuple[int, ...] = (),
                gate: bool = True) -> CorrectionResult:
        """Gated EKF correction with measurement ``z`` (m,), prediction ``hx`` (m,), Jacobian ``H``
        (m, 10) and noise ``R`` (m, m).

        Rows listed in ``angle_rows`` have their residual wrapped into [-pi, pi). With
        ``gate=False`` the innovation is applied whatever its size (a source re-locking).
        """
        y = np.asarray(z, dtype=float) - hx
        for i in angle_rows:
            y[i] = math.remainder(y[i], _TWO_PI)
        P = self.P
        PHT = P @ H.T
        S = H @ PHT + R
        # One solve gives both S^-1 y (for the gate) and S^-1 H P = K' (S and P are symmetric).
        sol = np.linalg.solve(S, np.column_stack((y, PHT.T)))
        d2 = float(y @ sol[:, 0])
        dof = y.shape[0]
        if gate and not d2 <= self._gates[dof - 1]:  # "not <=" also rejects a NaN distance
            return CorrectionResult(False, d2, dof)
        K = sol[:, 1:].T
        self.y, self.S, self.K = y, S, K
        self.x = self.x + K @ y
        self.x[YAW] = math.remainder(self.x[YAW], _TWO_PI)
        I_KH = self._I - K @ H
        # P = (I-KH)P(I-KH)' + KRK'  (Joseph form: stays symmetric PD for a non-optimal K)
        P = I_KH @ P @ I_KH.T + K @ R @ K.T
        self.P = 0.5 * (P + P.T)
        self._log_likelihood = self._likelihood = self._mahalanobis = None
        return CorrectionResult(True, d2, dof)

    def correct_selected(self, z: NDArray[np.float64], index: NDArray[np.intp], R: NDArray[np.float64],
                         *, angle_rows: tuple[int, ...] = (), gate: bool = True) -> CorrectionResult:
        """`correct` for a measurement ``z`` (m,) float array of state components directly:
        ``h(x) = x[index]``.

        Every observation model of this filter is of this form once expressed in the world frame
        (navdata velocities rotated with the filter yaw, poses as position and Euler angles), and
        ``H`` being a row selection turns ``P H'`` into column picking: the same update at about
        half the cost of the general path.

        ``S`` is factored once (Cholesky, LAPACK ``dposv``) and the factor solves both
        ``K' = S^-1 H P`` and ``S^-1 y``; a non positive-definite (or non-finite) ``S`` rejects
        the measurement. A single row (the ultrasound height) takes a scalar path without LAPACK.
        """
        if index.shape[0] == 1:
            return self.correct_scalar(float(z[0]), int(index[0]), float(R[0, 0]),
                                       angle=bool(angle_rows), gate=gate)
        x, P = self.x, self.P
        y = z - x.take(index)
        for i in angle_rows:
            y[i] = math.remainder(y[i], _TWO_PI)
        # ndarray.take: the same as P[:, index], without fancy indexing's overhead (3x here)
        PHT = P.take(index, 1)
        S = PHT.take(index, 0) + R
        dof = y.shape[0]
        # One Cholesky factorisation of the small SPD S (m <= 7): K' = S^-1 (P H')' and S^-1 y.
        c, Kt, info = dposv(S, PHT.T, 1)  # lower=1 (positional: f2py's keyword parsing costs)
        if info != 0:  # S not positive definite: nothing trustworthy to apply
            return _tuple_new(CorrectionResult, (False, math.inf, dof))
        w, _ = dpotrs(c, y, 1)
        d2 = float(y.dot(w))
        if not math.isfinite(d2) or (gate and not d2 <= self._gates[dof - 1]):
            return _tuple_new(CorrectionResult, (False, d2, dof))
        K = Kt.T  # K = P H' S^-1 (10, m)
        self.y, self.S, self.K = y, S, K
        x = x + PHT.dot(w)  # K y
        x[YAW] = math.remainder(x[YAW], _TWO_PI)
        self.x = x
        # P = (I-KH)P = P - K H P = P - PH' K', symmetrised. For the gain K = P H' S^-1 this is
        # the Joseph form's matrix ((I-KH)P(I-KH)' + KRK' = A - (A H' - K R) K' with A H' = K R);
        # the Joseph form's extra terms only guard against a gain that is not that one, and here
        # K comes from the Cholesky factor of S. Five fewer small-matrix operations on the 200 Hz
        # path; tests/estimation/test_ekf.py checks it against filterpy's Joseph update (1e-12)
        # and symmetric positive definite over 5000 steps with a 1 mrad pose every 7th.
        A = P - PHT.dot(Kt)
        A += A.T
        A *= 0.5
        self.P = A
        self._log_likelihood = self._likelihood = self._mahalanobis = None
        return _tuple_new(CorrectionResult, (True, d2, dof))

    def correct_scalar(self, z: float, i: int, r: float, *, angle: bool = False,
                       gate: bool = True) -> CorrectionResult:
        """`correct_selected` of one state component: measurement ``z`` of ``x[i]`` with variance
        ``r`` (``angle``: the residual is wrapped).

        With ``s = P_ii + r`` and ``k = P e_i / s`` the Joseph form reduces (in exact arithmetic) to
        ``P - p p' / s`` (``p = P e_i``): ``(I - k e_i') P e_i = p r / s = k r``, so the Joseph
        correction terms ``-(A e_i) k' + r k k'`` cancel exactly. ``p p'`` is computed as an outer
        product, so the result is exactly symmetric.
        """
        x, P = self.x, self.P
        y = z - float(x[i])
        if angle:
            y = math.remainder(y, _TWO_PI)
        p = P[:, i]
        s = float(p[i]) + r
        d2 = y * y / s if s > 0.0 else math.inf
        if not math.isfinite(d2) or (gate and not d2 <= self._gates[0]):
            return _tuple_new(CorrectionResult, (False, d2, 1))
        k = p / s
        self.y, self.S, self.K = np.array([y]), np.array([[s]]), k[:, None]
        x = x + k * y
        x[YAW] = math.remainder(x[YAW], _TWO_PI)
        self.x = x
        self.P = P - np.multiply.outer(p, p) * (1.0 / s)
        self._log_likelihood = self._likelihood = self._mahalanobis = None
        return _tuple_new(CorrectionResult, (True, d2, 1))
