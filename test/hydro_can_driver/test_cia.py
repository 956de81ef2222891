"""CiA 408 spool scaling: counts <-> metres, one place for the driver and the emulator."""

from __future__ import annotations

import pytest

from hydro_can_driver.cia import SPOOL_FULL_SCALE, spool_counts, spool_m_of


def test_spool_counts_scale_round_and_clamp_to_the_cia_408_full_scale():
    assert spool_counts(0.5e-3, 1e-3) == SPOOL_FULL_SCALE // 2
    assert spool_counts(-2e-3, 1e-3) == -SPOOL_FULL_SCALE  # clamped
    assert spool_m_of(spool_counts(3.3e-4, 1e-3), 1e-3) == pytest.approx(3.3e-4, abs=1e-3 / 16384)
