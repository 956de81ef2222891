"""The identification experiments there are, by name (light: the CLI offers them)."""

from __future__ import annotations

__all__ = ["EXPERIMENTS"]

#: command name -> (mode, excitation) of the experiment node
EXPERIMENTS: dict[str, tuple[str, str]] = {
    "chirp": ("spool", "chirp"),
    "steps": ("spool", "steps"),
    "prbs": ("spool", "prbs"),
    "force-chirp": ("force", "chirp"),
    # the pendulum catch from -16 deg: balancer and servo move a free piston (b from Cc)
    "balance": ("watch", "chirp"),
}
