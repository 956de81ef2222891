"""Parameters every node shares (declared once, set under ``/**`` in the params file)."""

from __future__ import annotations

from hydro_model.paramspec import ParamSpec

__all__ = ["COMMON_SPECS"]

COMMON_SPECS: tuple[ParamSpec, ...] = (
    ParamSpec("rate_hz", "float", "Hz", "node rate: sample, control and command period", 10.0, 1e5),
)
