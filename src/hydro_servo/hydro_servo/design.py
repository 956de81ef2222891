"""The 2DOF force-servo design of Sec. III: coprime factors, Bezout, free parameters Q, R.

Transfer functions are :class:`Tf` objects (numerator/denominator polynomials in ``s``,
descending powers). Everything follows docs/theory.md sec. 3-5:

* eq. (9):  ``Np = (u1 u2 u3 s + u3)/(s+alpha)^2``, ``Dp = (u1 s^2 + s)/(s+alpha)^2``
* eq. (11): ``Ns = alpha^2/u3``, ``Ds = 1/u1`` solve ``Np Ns + Dp Ds = 1`` (eq. 12)
* eq. (10): ``F_B = (Ns + Q Dp)/(Ds - Q Np)``, ``F_F = R/(Ds - Q Np)``
* the paper's choice: ``Q = (Kp Ds - Ns)/(Dp + Kp Np)`` (eq. 13, whose printed s^1
  coefficient is garbled) gives ``F_B = Kp``; ``R = 1/(Np (Tr s + 1))`` (the stated intent
  of eq. 14) gives ``C_f/C_f^d = 1/(Tr s + 1)``.
* beyond the paper, ``proposed_i`` (docs/theory.md sec. 5b): any wanted ``F_B`` comes from
  ``Q = (F_B Ds - Ns)/(Dp + F_B Np)``; for ``F_B = Kp + Ki/s`` this ``Q`` is stable when the
  nominal loop's characteristic polynomial ``u1 s^3 + (1 + Kp u1 u2 u3) s^2 + (Kp u3 + Ki
  u1 u2 u3) s + Ki u3`` is Hurwitz. With the same ``R``, ``F_F = (s/unc + F_B)/(Tr s + 1)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from hydro_model import UncertaintyFactor

__all__ = [
    "Tf",
    "TwoDofDesign",
    "alpha",
    "bezout",
    "coprime_factors",
    "paper_design",
    "pi_design",
    "printed_q13",
    "q_for_feedback",
]


def _cancel(zeros: list[complex], poles: list[complex], tol: float) -> tuple[list, list]:
    zs, ps = list(zeros), list(poles)
    keep = []
    for z in zs:
        i = next((j for j, p in enumerate(ps) if abs(p - z) <= tol * max(1.0, abs(z))), None)
        if i is None:
            keep.append(z)
        else:
            ps.pop(i)
    return keep, ps


def _common(a: list[complex], b: list[complex]) -> tuple[list, list, list]:
    """Split root lists into (common, only in a, only in b), matching exact values."""
    rest_b = list(b)
    common, only_a = [], []
    for r in a:
        if r in rest_b:
            rest_b.remove(r)
            common.append(r)
        else:
            only_a.append(r)
    return common, only_a, rest_b


@dataclass(frozen=True)
class Tf:
    """A rational transfer function as zeros, poles [rad/s] and gain (``k prod(s-z)/prod(s-p)``).

    Products and quotients are exact bookkeeping; a sum builds the numerator polynomial in
    a frequency-scaled variable and cancels roots it shares with the denominator.
    """

    zeros: tuple[complex, ...]
    poles: tuple[complex, ...]
    gain: float

    TOL: ClassVar[float] = 1e-4  # roots closer than this (relative) are one root

    @staticmethod
    def of(num: list[float] | np.ndarray, den: list[float] | np.ndarray) -> Tf:
        """Build from polynomial coefficients in ``s`` (descending powers)."""
        n = np.trim_zeros(np.asarray(num, float), "f")
        d = np.trim_zeros(np.asarray(den, float), "f")
        return Tf._make(list(np.roots(n)), list(np.roots(d)), float(n[0] / d[0]))

    @staticmethod
    def zpk(zeros: list[complex], poles: list[complex], gain: float) -> Tf:
        """Build from zeros, poles and gain."""
        return Tf._make(list(zeros), list(poles), gain)

    @staticmethod
    def _make(zeros: list[complex], poles: list[complex], gain: float) -> Tf:
        z, p = _cancel(zeros, poles, Tf.TOL)
        return Tf(tuple(complex(x) for x in z), tuple(complex(x) for x in p), float(gain))

    @staticmethod
    def const(k: float) -> Tf:
        """A static gain."""
        return Tf((), (), float(k))

    def __mul__(self, o: Tf) -> Tf:
        return Tf._make([*self.zeros, *o.zeros], [*self.poles, *o.poles], self.gain * o.gain)

    def __truediv__(self, o: Tf) -> Tf:
        if o.gain == 0.0:
            raise ZeroDivisionError("division by a zero transfer function")
        return Tf._make([*self.zeros, *o.poles], [*self.poles, *o.zeros], self.gain / o.gain)

    def __add__(self, o: Tf) -> Tf:
        common, pa, pb = _common(list(self.poles), list(o.poles))
        roots = [*self.zeros, *o.zeros, *self.poles, *o.poles]
        w = max([1.0, *(abs(r) for r in roots)])
        na = (
            self.gain
            * w ** (len(self.zeros) + len(pb))
            * (
                np.real(np.poly([z / w for z in [*self.zeros, *pb]]))
                if (self.zeros or pb)
                else np.ones(1)
            )
        )
        nb = (
            o.gain
            * w ** (len(o.zeros) + len(pa))
            * (
                np.real(np.poly([z / w for z in [*o.zeros, *pa]]))
                if (o.zeros or pa)
                else np.ones(1)
            )
        )
        num = np.polyadd(na, nb)
        num = np.trim_zeros(np.where(np.abs(num) < 1e-14 * np.max(np.abs(num)), 0.0, num), "f")
        if num.size == 0:
            return Tf.const(0.0)
        zeros = [w * r for r in np.roots(num)] if num.size > 1 else []
        return Tf._make(zeros, [*common, *pa, *pb], float(num[0]) / w ** (num.size - 1))

    def __sub__(self, o: Tf) -> Tf:
        return self + Tf(o.zeros, o.poles, -o.gain)

    def __call__(self, s: complex | np.ndarray) -> complex | np.ndarray:
        s = np.asarray(s, dtype=complex)
        out = np.full(s.shape, self.gain, dtype=complex)
        for z in self.zeros:
            out = out * (s - z)
        for p in self.poles:
            out = out / (s - p)
        return out

    def s_coeffs(self) -> tuple[np.ndarray, np.ndarray]:
        """Numerator and denominator polynomials in ``s`` (descending), denominator monic."""
        num = self.gain * np.real(np.poly(self.zeros)) if self.zeros else np.array([self.gain])
        den = np.real(np.poly(self.poles)) if self.poles else np.array([1.0])
        return num, den

    @property
    def dc_gain(self) -> float:
        """Value at ``s = 0``."""
        return float(np.real(self(0.0)))


def alpha(unc: UncertaintyFactor) -> float:
    """``alpha = (1 + sqrt(1 - u2)) / (u1 u2)`` of eq. (9)."""
    return (1.0 + math.sqrt(1.0 - unc.u2)) / (unc.u1_s * unc.u2)


def coprime_factors(unc: UncertaintyFactor) -> tuple[Tf, Tf]:
    """``Np, Dp`` of eq. (9): ``P = Np/Dp = unc(s)/s``."""
    a = alpha(unc)
    u1, u2, u3 = unc.u1_s, unc.u2, unc.u3
    poles = [-a, -a]
    return (
        Tf.zpk([-1.0 / (u1 * u2)], poles, u1 * u2 * u3),
        Tf.zpk([0.0, -1.0 / u1], poles, u1),
    )


def bezout(unc: UncertaintyFactor) -> tuple[Tf, Tf]:
    """``Ns, Ds`` of eq. (11), the special solution of eq. (12)."""
    return Tf.const(alpha(unc) ** 2 / unc.u3), Tf.const(1.0 / unc.u1_s)


@dataclass(frozen=True)
class TwoDofDesign:
    """The general 2DOF parametrisation (10) for given free parameters ``Q``, ``R``."""

    unc: UncertaintyFactor
    q: Tf
    r: Tf

    @property
    def feedback(self) -> Tf:
        """``F_B = (Ns + Q Dp) / (Ds - Q Np)``."""
        np_, dp = coprime_factors(self.unc)
        ns, ds = bezout(self.unc)
        return (ns + self.q * dp) / (ds - self.q * np_)

    @property
    def feedforward(self) -> Tf:
        """``F_F = R / (Ds - Q Np)``."""
        np_, _ = coprime_factors(self.unc)
        _, ds = bezout(self.unc)
        return self.r / (ds - self.q * np_)

    def reference_to_output(self) -> Tf:
        """``C_f / C_f^d = P F_F / (1 + P F_B)`` on the design plant (equals ``Np R``)."""
        np_, dp = coprime_factors(self.unc)
        plant = np_ / dp
        return plant * self.feedforward / (Tf.const(1.0) + plant * self.feedback)


def paper_design(unc: UncertaintyFactor, kp_1_s: float, tr_s: float) -> TwoDofDesign:
    """The paper's instance: ``F_B = Kp`` and ``C_f/C_f^d = 1/(Tr s + 1)``."""
    np_, dp = coprime_factors(unc)
    ns, ds = bezout(unc)
    kp = Tf.const(kp_1_s)
    q = (kp * ds - ns) / (dp + kp * np_)
    r = Tf.const(1.0) / (np_ * Tf.zpk([-1.0 / tr_s], [], tr_s))
    return TwoDofDesign(unc, q, r)


def q_for_feedback(unc: UncertaintyFactor, feedback: Tf) -> Tf:
    """The Youla parameter that yields the feedback ``F_B``: ``(F_B Ds - Ns)/(Dp + F_B Np)``
    (eq. 10 solved for ``Q``)."""
    np_, dp = coprime_factors(unc)
    ns, ds = bezout(unc)
    return (feedback * ds - ns) / (dp + feedback * np_)


def pi_design(unc: UncertaintyFactor, kp_1_s: float, ki_1_s2: float, tr_s: float) -> TwoDofDesign:
    """``F_B = Kp + Ki/s`` (integral action on ``C_f``) with the paper's ``R``:
    ``C_f/C_f^d = 1/(Tr s + 1)`` still; raises ValueError if ``Q`` is unstable."""
    np_, _ = coprime_factors(unc)
    pi = Tf.zpk([-ki_1_s2 / kp_1_s], [0.0], kp_1_s) if ki_1_s2 > 0 else Tf.const(kp_1_s)
    q = q_for_feedback(unc, pi)
    if any(p.real >= 0 for p in q.poles):
        raise ValueError(f"Kp {kp_1_s:g}, Ki {ki_1_s2:g}: Q has unstable poles {q.poles}")
    r = Tf.const(1.0) / (np_ * Tf.zpk([-1.0 / tr_s], [], tr_s))
    return TwoDofDesign(unc, q, r)


def printed_q13(unc: UncertaintyFactor, kp_1_s: float) -> Tf:
    """Eq. (13) exactly as printed (kept to show where it agrees with the derivation)."""
    u1, u2, u3, kp = unc.u1_s, unc.u2, unc.u3, kp_1_s
    sq = math.sqrt(1 - u2)
    q2 = u1**2 * u2**2 * (u2 - 2 - 2 * sq + kp * u1 * u2**2 * u3)
    q1 = 2 * u1 * u2 * (3 * u2 - 4 + kp * u1 * u2**2 * u3 + sq * (u2 - 4 + kp * u1**2 * u2**3 * u3))
    q0 = (
        8 * u2
        - u2**2
        - 8
        + sq * (2 * u2 - 6)
        - 2 * (1 - u2) ** 1.5
        + kp * u1 * u2**2 * u3 * (2 + 2 * sq - u2)
    )
    den = [
        u1**5 * u2**4 * u3,
        kp * u1**5 * u2**5 * u3**2 + u1**4 * u2**4 * u3,
        kp * u1**4 * u2**4 * u3**2,
    ]
    return Tf.of([q2, q1, q0], den)
