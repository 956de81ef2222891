"""The two force servos in Casimir coordinates (docs/theory.md sec. 5), ending in ``u = v/g_f``.

Both act on ``r = F^d + K(s)`` and ``y = C_f = K(s) + F`` (eq. 5):

* conventional, eq. (15): ``v = Kp (r - y) + s/(Td s + 1) r``
* proposed 2DOF, eq. (10): ``v = F_F(s) r - F_B(s) y`` with the paper's ``Q``, ``R``, for
  which ``F_B = Kp`` exactly (:mod:`hydro_servo.design`).

The spool command is ``u = v / g_f`` (eq. 6, nominal model, sign of ``v``, pressure guard),
saturated to the spool travel.
"""

from __future__ import annotations

from dataclasses import dataclass

from hydro_model import NominalParams, casimir_potential, driving_force, input_gain

from .design import Tf, paper_design
from .filters import DiscreteFilter, tustin

__all__ = ["SERVO_KINDS", "ForceServo", "ServoOutput", "ServoSettings"]

SERVO_KINDS = ("proposed", "conventional")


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
        if st.kind == "proposed":
            design = paper_design(nominal.uncertainty, st.kp_1_s, st.tr_s)
            self.feedback_tf = design.feedback
            self.feedforward_tf = design.feedforward
        else:
            self.feedback_tf = Tf.const(st.kp_1_s)
            derivative = Tf.zpk([0.0], [-1.0 / st.td_s], 1.0 / st.td_s)
            self.feedforward_tf = Tf.const(st.kp_1_s) + derivative
        if self.feedback_tf.zeros or self.feedback_tf.poles:
            raise ValueError(f"F_B is not a static gain: {self.feedback_tf}")
        self.kp = self.feedback_tf.gain
        self.ff = DiscreteFilter(*tustin(self.feedforward_tf, st.rate_hz, st.prewarp_hz))

    def reset(self, f_ref_n: float, s_m: float) -> None:
        """Start from steady state for the reference ``f_ref_n`` at piston ``s_m``."""
        self.ff.reset(f_ref_n + casimir_potential(self.nominal, s_m))

    def update(self, f_ref_n: float, s_m: float, p_cap_pa: float, p_rod_pa: float) -> ServoOutput:
        """One sample: measured ``s``, ``p+``, ``p-`` and the desired force ``F^d``."""
        nom = self.nominal
        k = casimir_potential(nom, s_m)
        force = driving_force(nom, p_cap_pa, p_rod_pa)
        r = f_ref_n + k
        y = k + force
        v = self.ff.step(r) - self.kp * y
        g = input_gain(
            nom, s_m, p_cap_pa, p_rod_pa, 1.0 if v >= 0 else -1.0, self.settings.gf_guard_pa
        )
        u = v / g
        lim = self.settings.spool_limit_m
        sat = abs(u) > lim
        if sat:
            u = lim if u > 0 else -lim
        return ServoOutput(u, v, r, y, force, sat)
