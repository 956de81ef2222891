"""The force servos there are, by name (light: the CLI offers them without the design)."""

from __future__ import annotations

__all__ = ["SERVO_KINDS"]

#: eq. (10) proposed, the conventional servo of Sec. IV, and eq. (10) with integral action
SERVO_KINDS = ("proposed", "conventional", "proposed_i")
