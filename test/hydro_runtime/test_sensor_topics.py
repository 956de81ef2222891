"""The sample assembler: parts gathered by stamp, older incomplete ones dropped and counted."""

from __future__ import annotations

from hydro_runtime.sensor_topics import SampleAssembler


def test_a_sample_is_returned_once_all_three_parts_are_in():
    a = SampleAssembler()
    assert a.add(1, 0, 3e6) is None and a.add(1, 1, 2e6) is None
    assert a.add(1, 2, 0.01) == [3e6, 2e6, 0.01]


def test_older_incomplete_samples_are_dropped_and_counted():
    a = SampleAssembler()
    a.add(1, 0, 3e6)  # sample 1 never completes
    for i, v in enumerate((3e6, 2e6, 0.0)):
        parts = a.add(2, i, v)
    assert parts == [3e6, 2e6, 0.0] and a.skipped_incomplete == 1
    a.done_stamp = 2
    assert a.add(1, 1, 2e6) is None and a.add(2, 0, 1.0) is None  # not newer: ignored
