"""The two force servos in Casimir coordinates (docs/theory.md sec. 5), ending in ``u = v/g_f``.

Both act on ``r = F^d + K(s)`` and ``y = C_f = K(s) + F`` (eq. 5):

* conventional, eq. (15): ``v = Kp (r - y) + s/(Td s + 1) r``
* proposed 2DOF, eq. (10): ``v = F_F(s) r - F_B(s) y`` with the paper's ``Q``, ``R``, for
  which ``F_B = Kp`` exactly (:mod:`hydro_servo.design`).
* ``proposed_i`` (beyond the paper): the same ``R`` with the ``Q`` of ``F_B = Kp + Ki/s``
  (:func:`hydro_servo.design.pi_design`), run as ``v = s/(unc (Tr s+1)) r + Kp e + Ki int e``
  with ``e = r/(Tr s+1) - y``: the inverse-lag feedforward, and a PI on the reference
  model's error whose integral stops while the spool saturates in the error's direction
  (anti-windup, conditional integration).

The spool command is ``u = v / g_f`` (eq. 6, nominal model, sign of ``v``, pressure guard),
saturated to the spool travel.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hydro_model import NominalParams, casimir_potential

from . import law as L
from .design import Tf, paper_design, pi_design
from .filters import DiscreteFilter, tustin
from .kinds import SERVO_KINDS

__all__ = ["SERVO_KINDS", "ForceServo", "ServoOutput", "ServoSettings"]

#: no reference model: an empty filter (y = 0 x) the law does not read or write
_NO_FILTER = (np.zeros(1), np.ones(1), np.zeros(0))


@dataclass(frozen=True)
class ServoSettings:
    """Gains and implementation settings shared by both servos."""

    kind: str
    kp_1_s: float
    tr_s: float
    td_s: float
    rate_hz: float
    spool_limit_m: float
    gf_guard_pa: float
    prewarp_hz: float
    ki_1_s2: float = 0.0  # proposed_i: integral gain Ki on C_f [1/s^2]


@dataclass(frozen=True)
class ServoOutput:
    """One servo update: spool command and the internal signals (SI units)."""

    u_m: float
    v_n_s: float
    r_n: float
    y_n: float
    force_n: float
    saturated: bool


class ForceServo:
    """A force servo (either kind) running at ``rate_hz``."""

    def __init__(self, nominal: NominalParams, settings: ServoSettings) -> None:
        if settings.kind not in SERVO_KINDS:
            raise ValueError(f"servo kind {settings.kind!r}; expected one of {SERVO_KINDS}")
        self.nominal = nominal
        self.settings = settings
        st = settings
        self.state = [0.0]  # proposed_i: Ki int e [N/s] (law.servo_step's state)
        self.ref_model: DiscreteFilter | None = None
        if st.kind == "proposed":
            design = paper_design(nominal.uncertainty, st.kp_1_s, st.tr_s)
            self.feedback_tf = design.feedback
            self.feedforward_tf = design.feedforward
        elif st.kind == "proposed_i":
            design = pi_design(nominal.uncertainty, st.kp_1_s, st.ki_1_s2, st.tr_s)
            self.feedback_tf = design.feedback
            self.feedforward_tf = design.feedforward
            unc = nominal.uncertainty
            lag = Tf.of(*unc.num_den())  # unc(s)
            model = Tf.zpk([], [-1.0 / st.tr_s], 1.0 / st.tr_s)  # 1/(Tr s + 1)
            inverse = Tf.zpk([0.0], [], 1.0) / lag * model  # s/(unc (Tr s + 1))
            self.ref_model = DiscreteFilter(*tustin(model, st.rate_hz, st.prewarp_hz))
            self.ff = DiscreteFilter(*tustin(inverse, st.rate_hz, st.prewarp_hz))
            self.kp = st.kp_1_s
            self.ki = st.ki_1_s2
            self._pack()
            return
        else:
            self.feedback_tf = Tf.const(st.kp_1_s)
            derivative = Tf.zpk([0.0], [-1.0 / st.td_s], 1.0 / st.td_s)
            self.feedforward_tf = Tf.const(st.kp_1_s) + derivative
        if self.feedback_tf.zeros or self.feedback_tf.poles:
            raise ValueError(f"F_B is not a static gain: {self.feedback_tf}")
        self.kp = self.feedback_tf.gain
        self.ki = 0.0
        self.ff = DiscreteFilter(*tustin(self.feedforward_tf, st.rate_hz, st.prewarp_hz))
        self._pack()

    def _pack(self) -> None:
        """The arrays :func:`hydro_servo.law.servo_step` reads."""
        st = self.settings
        # Python floats for the node (numpy scalars are slow one at a time); a batch
        # stacks them into arrays
        cfg = [0.0] * L.N_CFG
        cfg[L.C_KP] = float(self.kp)
        cfg[L.C_KI] = float(self.ki)
        cfg[L.C_RATE] = float(st.rate_hz)
        cfg[L.C_LIMIT] = float(st.spool_limit_m)
        cfg[L.C_GUARD] = float(st.gf_guard_pa)
        cfg[L.C_REF_MODEL] = 0.0 if self.ref_model is None else 1.0
        self.cfg = cfg
        self.nv = list(self.nominal.packed)

    @property
    def ref_arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The reference model's ``b``, ``a`` and state (read at each call: a reset gives
        the filter a new state array), or an empty filter without one."""
        rm = self.ref_model
        return (rm.b, rm.a, rm.z) if rm is not None else _NO_FILTER

    @property
    def integral_n_s(self) -> float:
        """``proposed_i``: the integral term ``Ki int e`` [N/s] (0 for the other kinds)."""
        return float(self.state[0])

    def reset(self, f_ref_n: float, s_m: float) -> None:
        """Start from steady state for the reference ``f_ref_n`` at piston ``s_m``."""
        r0 = f_ref_n + casimir_potential(self.nominal, s_m)
        self.ff.reset(r0)
        if self.ref_model is not None:
            self.ref_model.reset(r0)
            self.state[0] = 0.0

    def update(self, f_ref_n: float, s_m: float, p_cap_pa: float, p_rod_pa: float) -> ServoOutput:
        """One sample: measured ``s``, ``p+``, ``p-`` and the desired force ``F^d``
        (:func:`hydro_servo.law.servo_step`)."""
        rm_b, rm_a, rm_z = self.ref_arrays
        ff = self.ff
        u, v, r, y, force, sat = L.servo_step(
            self.cfg,
            self.nv,
            ff.b,
            ff.a,
            ff.z,
            rm_b,
            rm_a,
            rm_z,
            self.state,
            f_ref_n,
            s_m,
            p_cap_pa,
            p_rod_pa,
        )
        return ServoOutput(float(u), float(v), float(r), float(y), float(force), bool(sat))

    def law(self, r_n: float, y_n: float) -> tuple[float, float]:
        """One sample of the control law (:func:`hydro_servo.law.law_step`): ``v`` [N/s]
        and the reference model's error ``e`` [N] (``proposed_i``; else 0)."""
        rm_b, rm_a, rm_z = self.ref_arrays
        v, e = L.law_step(self.cfg, self.ff.b, self.ff.a, self.ff.z, rm_b, rm_a, rm_z,
                          self.state, r_n, y_n)  # fmt: skip
        return float(v), float(e)

    def integrate(self, e_n: float, saturated: bool, u: float) -> None:
        """``proposed_i``: advance ``Ki int e``, except while the spool saturates in the
        direction the error pushes (conditional integration: no windup)."""
        L.integrate_step(self.cfg, self.state, e_n, saturated, u)
