"""The run figures read at a glance: axes scaled to what matters, events marked, legends
outside the data (checked on the matplotlib figures, from a synthetic run)."""

from __future__ import annotations

import numpy as np
import pytest

from hydro_bringup.analysis import RunSeries
from hydro_bringup.plots import phase_figure, step_figure, time_figure

N = 3000  # 3 s at 1 kHz


def _series(**custom_extra: str) -> RunSeries:
    t = np.arange(N) / 1000.0
    force = 100.0 * np.sin(2 * np.pi * 2 * t)
    ref_n = force.copy()
    ref_n[:5] = -5000.0  # F^d saturated at the first samples
    theta = np.where(t < 2.5, 0.05 * np.sin(5 * t), np.radians(-300.0))  # fell and unwrapped
    cmd_t = t.copy()
    keep = np.ones(N, dtype=bool)
    keep[1000:1010] = False  # ten samples the servo skipped: no command, no stop
    keep[2000:2005] = False  # five explicit stops (commands without a position)
    custom = {
        "experiment": "pendulum",
        "servo": "proposed",
        "balancer_law": "lqr",
        "control_start_s": "0.1",
        "angle_limit_deg": "30.0",
        "cap_stroke_m": "0.038",
        "rod_stroke_m": "0.038",
        **custom_extra,
    }
    z = np.zeros(N)
    return RunSeries(
        t_s=t,
        cap_pa=np.full(N, 3.6e6),
        rod_pa=np.full(N, 3.4e6),
        force_n=force,
        piston_m=0.01 * np.sin(t),
        joint_rad=z,
        pendulum_rad=theta,
        spool_m=z,
        ref_t_s=t,
        ref_n=ref_n,
        cmd_t_s=cmd_t[keep],
        cmd_m=1e-4 * np.sin(t)[keep],
        custom=custom,
        counts={},
        damaged=[],
        stop_commands=5,
        stop_t_s=t[2000:2005],
    )


def _labels(ax) -> list[str]:
    return [h.get_label() for h in ax.get_legend_handles_labels()[0]]


@pytest.fixture
def time_fig():
    fig = time_figure(_series(), "Pendulum, proposed servo, lqr balancer", {"settle_time_s": 0.9})
    fig.canvas.draw()
    yield fig
    import matplotlib.pyplot as plt

    plt.close(fig)


def test_force_axis_shows_the_balancing_range_not_the_saturated_reference(time_fig):
    force = next(ax for ax in time_fig.axes if ax.get_ylabel() == "force [N]")
    lo, hi = force.get_ylim()
    assert -200 < lo < -100 and 100 < hi < 200


def test_a_clipped_force_axis_says_so_and_marks_where(time_fig):
    force = next(ax for ax in time_fig.axes if ax.get_ylabel() == "force [N]")
    lo, _ = force.get_ylim()
    assert force.get_title(loc="right") == "axis clipped (red marks): F^d -5000 to 100 N"
    marks = [ln for ln in force.lines if ln.get_marker() == "v"]
    assert len(marks) == 1 and np.allclose(marks[0].get_ydata(), lo)
    assert len(marks[0].get_xdata()) == 5  # the five saturated samples, each marked


def test_the_phase_colours_span_the_motion_not_the_whole_run():
    s = _series()
    t = s.t_s
    caught = np.radians(-16.0) * np.exp(-t / 0.1)  # over within half a second of 3 s
    fig = phase_figure(RunSeries(**{**s.__dict__, "pendulum_rad": caught}), "Pendulum")
    (sc,) = fig.axes[0].collections
    assert 0.3 < sc.norm.vmax < 1.0
    bar = fig.axes[-1]
    assert "later: the top colour" in bar.get_ylabel()
    fig.canvas.draw()  # the legend: inside the trajectory's panel, each entry with its marker
    legend = fig.axes[0].get_legend()
    renderer = fig.canvas.get_renderer()
    box, panel = legend.get_window_extent(renderer), fig.axes[0].get_window_extent(renderer)
    assert panel.x0 <= box.x0 and box.x1 <= panel.x1
    assert [h.get_marker() for h in legend.legend_handles] == ["o", "x"]
    full = phase_figure(s, "Pendulum")  # moving to its end: the whole run
    assert full.axes[0].collections[0].norm.vmax == pytest.approx(t[-1])


def test_pressures_piston_end_stops_and_wrapped_angles_are_shown(time_fig):
    by_label = {ax.get_ylabel(): ax for ax in time_fig.axes}
    assert {"p+ (cap)", "p- (rod)"} <= set(_labels(by_label["pressure [MPa]"]))
    stops = [t.get_text().strip() for t in by_label["piston [mm]"].texts]
    assert stops.count("end stop") == 2
    theta = by_label["angle [deg]"].lines[0].get_ydata()
    assert np.all(np.abs(theta) <= 180.0) and theta[-1] == pytest.approx(60.0)  # -300 deg


def test_events_and_safe_samples_are_marked(time_fig):
    spool = time_fig.axes[0]
    labels = _labels(spool)
    assert {"control start", "settled", "gave up"} <= set(labels)
    # the skipped samples and the stops, each at its own instant
    assert "no command (15 samples: valve safe)" in labels
    marks = next(ln for ln in spool.lines if ln.get_label().startswith("no command"))
    want = np.concatenate([np.arange(1000, 1010), np.arange(2000, 2005)]) / 1000.0
    assert np.array_equal(np.asarray(marks.get_xdata()), want)


def test_legends_sit_outside_the_data(time_fig):
    renderer = time_fig.canvas.get_renderer()
    for ax in time_fig.axes:
        legend = ax.get_legend()
        if legend is not None:
            assert legend.get_window_extent(renderer).x0 >= ax.get_window_extent(renderer).x1


def test_step_figure_zooms_the_transient_and_marks_error_and_overshoot():
    s = _series(experiment="step", step_time_s="1.0", force_ref_n="100.0")
    fig = step_figure(
        s,
        "Force step to 100.0 N, proposed servo",
        {
            "steady_state_error_n": 0.5,
            "overshoot_rel": 0.12,
        },
    )
    zoom = next(ax for ax in fig.axes if "after the step" in ax.get_xlabel())
    lo, hi = zoom.get_xlim()
    assert -20 < lo < 0 and 90 < hi < 120  # [ms] around the step
    assert "overshoot 12 %" in zoom.get_title("right")
    assert "steady-state error 0.5 N" in zoom.get_title("right")
    assert fig._suptitle.get_text().lower().count("step") == 1


def test_no_code_names_in_the_phase_figure():
    fig = phase_figure(_series(), "Pendulum trajectory, proposed servo")
    text = [fig._suptitle.get_text()]
    for ax in fig.axes:
        text += [ax.get_xlabel(), ax.get_ylabel(), ax.get_title()]
    assert not [t for t in text if "_" in t], text


def test_a_run_that_ended_before_control_started_still_draws():
    """No sample after the control start and no F^d (a run that never got going): the
    figure is drawn with its default force axis instead of failing."""
    import dataclasses

    import matplotlib.pyplot as plt

    s = _series()
    n = 50  # 50 ms: the control starts at 0.1 s
    s = dataclasses.replace(
        s,
        **{f: getattr(s, f)[:n] for f in ("t_s", "cap_pa", "rod_pa", "force_n", "piston_m",
                                           "joint_rad", "pendulum_rad", "spool_m")},
        ref_t_s=np.empty(0),
        ref_n=np.empty(0),
        cmd_t_s=np.empty(0),
        cmd_m=np.empty(0),
        stop_t_s=np.empty(0),
        stop_commands=0,
    )  # fmt: skip
    fig = time_figure(s, "Pendulum", {})
    fig.canvas.draw()
    assert any(ax.get_ylabel() == "force [N]" for ax in fig.axes)
    plt.close(fig)
