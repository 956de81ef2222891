"""Run series from messages (:mod:`hydro_bringup.analysis`)."""

from __future__ import annotations

import numpy as np

from hydro_bringup.analysis import series_from_messages
from hydro_runtime import messages as m
from hydro_runtime import topics as T


def test_epoch_stamps_keep_every_command_on_its_sample():
    """Real-time stamps are epoch nanoseconds (1.8e18), which float64 holds only to 256 ns:
    the command and force-reference times are taken from t0 in integers, so each is exactly
    its sample's time (before, about a tenth of a real-time bag's commands missed their
    sample, and the fit took the previous command for them)."""
    rng = np.random.default_rng(1)
    t0 = 1_765_800_000_123_456_789
    stamps = t0 + np.arange(2000) * 1_000_000 + rng.integers(-300_000, 300_000, 2000)
    records = []
    for k, st in enumerate(int(s) for s in stamps):
        records += [
            (T.CAP_PRESSURE.name, m.fluid_pressure(st, "cap", 3e6 + k)),
            (T.ROD_PRESSURE.name, m.fluid_pressure(st, "rod", 3e6 - k)),
            (T.JOINT_STATES.name, m.joint_state(st, ("p", "j", "t", "s"), (0.0, 0.0, 0.0, 0.0))),
            (T.VALVE_COMMAND.name, m.joint_state(st, ("valve_spool",), (1e-6 * k,))),
            (T.FORCE_REF.name, m.wrench_x(st, float(k))),
        ]
    s = series_from_messages(records, {})
    assert s is not None and s.t_s.size == 2000
    assert np.array_equal(s.cmd_t_s, s.t_s) and np.array_equal(s.ref_t_s, s.t_s)
    assert np.array_equal(s.t_s, (stamps - stamps[0]) / 1e9)
    assert np.array_equal(s.cmd_m, 1e-6 * np.arange(2000))
