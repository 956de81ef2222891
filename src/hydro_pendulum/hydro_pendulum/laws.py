"""The balancer laws there are, by name (light: the CLI offers them without the design)."""

from __future__ import annotations

__all__ = ["BALANCER_LAWS"]

#: the paper's F^d = K_theta theta, the same with rate damping, and LQR on the linear chain
BALANCER_LAWS = ("paper", "paper_pd", "lqr")
