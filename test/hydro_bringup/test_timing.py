"""The real-time judgment: which figures make a run off time, and what the tests do with it
(test/realtime.py: a miss skips only on a run that did not keep time)."""

from __future__ import annotations

from typing import Any

import pytest

from hydro_bringup.timing import (
    OFF_TIME_FRACTION,
    observer_off_time,
    off_time,
    timing_figures,
    udp_receive_drops,
)

from ..realtime import judged_on_time, judged_recorded

ON_TIME = {
    "plant_sim": {"late_fraction": 0.002, "skipped_ticks": 0},
    "force_servo": {"servo_commands": 9990, "servo_stops": 10, "servo_skipped_stale_ref": 5},
    "recorder": {"recorder_input_age_max_us": 20_000, "skipped_ticks": 7},
}


def _with(node: str, **figures: float) -> dict[str, dict[str, float]]:
    stats = {n: dict(s) for n, s in ON_TIME.items()}
    stats[node].update(figures)
    return stats


def test_a_run_within_every_limit_is_on_time():
    figures = timing_figures(ON_TIME)
    assert figures["late_fraction"] == pytest.approx(0.002)
    assert figures["stale_ref_fraction"] == pytest.approx(5 / 10_000)
    assert figures["skipped_ticks"] == {}  # the recorder's stall is its lag, not control's
    assert off_time(figures) == [] and observer_off_time(figures) == []


@pytest.mark.parametrize(
    ("stats", "said"),
    [
        (_with("plant_sim", late_fraction=2 * OFF_TIME_FRACTION), "2.00 % of the valve side"),
        (_with("force_servo", servo_skipped_stale_ref=200), "found F^d stale"),
        (_with("plant_sim", skipped_ticks=150), "plant_sim skipped 150 ticks"),
    ],
)
def test_each_figure_past_its_limit_makes_the_run_off_time(stats, said):
    reasons = off_time(timing_figures(stats))
    assert len(reasons) == 1 and said in reasons[0], reasons


def test_a_starved_recorder_is_named_with_its_lag():
    figures = timing_figures(_with("recorder", recorder_input_age_max_us=1_500_000))
    assert off_time(figures) == []  # control kept time
    assert observer_off_time(figures) == [
        "a control message waited 1.50 s for the recorder (limit 1 s)"
    ]


def _outcome(judged: Any) -> str:
    """What a test whose assertion misses inside ``judged`` comes to: "skipped: why" or
    "failed: why" (a skip escaping here would skip this test instead of failing it)."""
    try:
        with judged:
            raise AssertionError("not balanced")
    except pytest.skip.Exception as e:
        return f"skipped: {e}"
    except AssertionError as e:
        return f"failed: {e}"
    return "passed"


def test_a_miss_on_a_run_off_time_skips_with_the_miss_and_the_figures():
    said = _outcome(judged_on_time(_with("plant_sim", late_fraction=0.05), "balance"))
    assert said.startswith("skipped: balance: not judged (not balanced)"), said
    assert "5.00 % of the valve side" in said
    starved = _with("recorder", recorder_input_age_max_us=3_000_000)
    said = _outcome(judged_recorded(starved, "every sample"))
    assert said.startswith("skipped: every sample: not judged (not balanced)"), said
    assert "waited 3.00 s for the recorder" in said


def test_a_miss_on_time_fails():
    assert _outcome(judged_on_time(ON_TIME, "balance")) == "failed: not balanced"
    assert _outcome(judged_recorded(ON_TIME, "every sample")) == "failed: not balanced"
    late = _with("plant_sim", late_fraction=0.05)  # the recorder kept up on a late run
    assert _outcome(judged_recorded(late, "every sample")) == "failed: not balanced"


def test_what_held_off_time_passes_and_says_so():
    late = _with("plant_sim", late_fraction=0.05)
    with pytest.warns(UserWarning, match="balance: held although the run did not keep"):
        with judged_on_time(late, "balance"):
            pass


def test_a_run_without_valve_side_figures_is_an_error_not_a_pass():
    with pytest.raises(AssertionError, match="no valve-side timing figures"):
        with judged_on_time({"force_servo": ON_TIME["force_servo"]}, "balance"):
            pass


def test_datagrams_dropped_at_full_buffers_are_the_observers_excuse_not_controls():
    figures = {**timing_figures(ON_TIME), "udp_receive_drops": 693}
    assert off_time(figures) == []
    assert observer_off_time(figures) == [
        "the kernel dropped 693 UDP datagrams at full receive buffers"
    ]
    assert observer_off_time({**figures, "udp_receive_drops": 0}) == []


def test_the_kernels_drop_count_is_read_from_its_udp_table(tmp_path):
    snmp = tmp_path / "snmp"
    snmp.write_text(
        "Ip: Forwarding DefaultTTL\nIp: 1 64\n"
        "Udp: InDatagrams NoPorts InErrors OutDatagrams RcvbufErrors SndbufErrors\n"
        "Udp: 29351304 1042881 550644 30952551 550612 0\n"
    )
    assert udp_receive_drops(snmp) == 550612
    snmp.write_text("Udp: InDatagrams\nUdp: 12\n")
    assert udp_receive_drops(snmp) is None  # no such column: the system does not say
    assert udp_receive_drops(tmp_path / "absent") is None
