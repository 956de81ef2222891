"""``hydro identify``: the built-in chirp (the plant's calibration against Table II), the
fit from experiment bags, and ``--sim`` (the chirp experiment on the SIL graph, then the fit
of its bag)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from hydro_bringup.cli import main
from hydro_model.identification import factor_response


@pytest.fixture(scope="module")
def ident(tmp_path_factory):
    out = tmp_path_factory.mktemp("ident")
    return out


@pytest.fixture(scope="module")
def builtin(ident):
    """`hydro identify --sim --builtin --json` on the configured plant."""
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert main(["identify", "--sim", "--builtin", "--json", "--out", str(ident / "b")]) == 0
    return json.loads(buf.getvalue()), ident / "b"


def test_identify_builtin_json(builtin, nominal):
    result, out = builtin
    for key in ("u1", "u2", "u3", "sample_rate_hz"):
        assert key in result
    assert result["sample_rate_hz"] == 1000.0
    # the calibrated plant matches Table II to a few per cent (docs/results.md: +0 %, +0 %)
    assert result["u1"] == pytest.approx(nominal.u1_s, rel=0.03)
    assert result["u3"] == pytest.approx(nominal.u3, rel=0.03)
    # u2's zero lies at 2 kHz, above the 500 Hz Nyquist frequency: the fit ends on its
    # lower bound (README, "Plant model"); a plant change that resolves it must say so there
    assert result["u2"] == pytest.approx(1e-4, rel=1e-3)
    assert (out / "identify_bode.png").stat().st_size > 10_000
    # where eq. (8) holds: past the fitted band's upper edge the hoses take over
    assert result["band_hz"][1] * 0.5 < result["valid_up_to_hz"] < 60.0


def test_the_valid_band_ends_where_the_measurement_leaves_eq_8():
    """Data of eq. (8) with an extra lag at 50 Hz (what the fit leaves out): valid up to
    where the lag's phase passes 10 deg (50 tan(10 deg) = 8.8 Hz); without it, everywhere;
    incoherent bins do not count."""
    import numpy as np

    from hydro_model.identification import factor_response, fit_uncertainty_factor, valid_up_to_hz

    rate = 1000.0
    f = np.linspace(0.5, 400.0, 800)
    h = factor_response(f, 2.7e-3, 0.029, 1.3, 6.0, rate)
    fit = fit_uncertainty_factor(f, h, np.ones_like(f), rate, band_hz=(1.0, 20.0))
    assert valid_up_to_hz(f, h, np.ones_like(f), fit) == pytest.approx(400.0, abs=1.0)
    lagged = h / (1 + 1j * f / 50.0)
    assert valid_up_to_hz(f, lagged, np.ones_like(f), fit) == pytest.approx(8.8, abs=0.6)
    coh = np.where(f > 5.0, 0.5, 1.0)  # nothing coherent beyond 5 Hz: nothing fails there
    assert valid_up_to_hz(f, lagged, coh, fit) <= 5.0


def test_identify_table_output(ident, capsys):
    """The printed table gives the fitted figures the JSON holds, beside Table II's."""
    args = ["identify", "--sim", "--builtin", "--duration", "20", "--out", str(ident / "t")]
    assert main([*args, "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert main([*args, "--overwrite"]) == 0
    rows = {}
    for line in capsys.readouterr().out.splitlines():
        cells = [c.strip() for c in line.split("\u2502") if c.strip()]
        if len(cells) >= 3 and cells[0] in ("u1 [s]", "u3"):
            rows[cells[0]] = cells
    # three significant digits, as printed
    assert float(rows["u1 [s]"][1]) == pytest.approx(result["table2"]["u1"], rel=6e-3)
    assert float(rows["u1 [s]"][2]) == pytest.approx(result["u1"], rel=6e-3)
    assert float(rows["u3"][2]) == pytest.approx(result["u3"], rel=6e-3)


def test_uncalibrated_hose_misses_table2(ident, capsys, nominal):
    """Steady laminar friction alone does not reproduce u1: the calibration matters."""
    args = [
        "identify",
        "--sim",
        "--builtin",
        "--json",
        "--out",
        str(ident / "raw"),
        "--set",
        "plant_sim.hose_unsteady_friction_scale=0.0",
    ]
    assert main(args) == 0
    result = json.loads(capsys.readouterr().out)
    assert abs(result["u1"] / nominal.u1_s - 1.0) > 0.3


@pytest.mark.parametrize("u2", [0.029, 0.3])
def test_fitter_recovers_a_known_factor_where_it_is_resolvable(u2):
    """Noise-free data of eq. (8) with a leak pole, sampled at 10 kHz (the zero at
    1/(u1 u2) inside the band): every parameter comes back."""
    import numpy as np

    from hydro_model.identification import factor_response, fit_uncertainty_factor

    rate = 10_000.0
    f = np.linspace(1.0, 2000.0, 400)
    h = factor_response(f, 2.7e-3, u2, 1.3, 6.0, rate)
    fit = fit_uncertainty_factor(f, h, np.ones_like(f), rate, band_hz=(1.0, 2000.0))
    assert fit.u1 == pytest.approx(2.7e-3, rel=1e-3)
    assert fit.u2 == pytest.approx(u2, rel=1e-2)
    assert fit.u3 == pytest.approx(1.3, rel=1e-3)


def _response_of(bag):
    """The bag's ``v -> C_f`` increment response, estimated here: the mcap library reads the
    samples and commands, the nominal model (Table II, as recorded) gives ``C_f`` (eq. 5)
    and ``v = g_f u`` (eq. 6), Welch's method the spectra."""
    import scipy.signal as sg
    from mcap.reader import make_reader
    from rosbags.typesys import Stores, get_typestore

    from hydro_bringup.setups import load_setup
    from hydro_model import casimir, input_gain

    store = get_typestore(Stores.ROS2_JAZZY)
    by_topic = {"/rig/pressure/cap": {}, "/rig/pressure/rod": {}, "/rig/joint_states": {},
                "/valve/command": {}}  # fmt: skip
    for f in bag.glob("*.mcap"):
        with f.open("rb") as fh:
            for schema, channel, msg in make_reader(fh).iter_messages(topics=list(by_topic)):
                m = store.deserialize_cdr(msg.data, schema.name)
                st = m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
                value = m.fluid_pressure if schema.name.endswith("FluidPressure") else m.position
                by_topic[channel.topic][st] = value
    cap, rod, js, cmd = by_topic.values()
    stamps = sorted(set(cap) & set(rod) & set(js) & {s for s, u in cmd.items() if len(u)})
    nom = load_setup(None).nominal
    x = [js[s][0] for s in stamps]
    y = np.array([casimir(nom, xi, cap[s], rod[s]) for xi, s in zip(x, stamps, strict=True)])
    u = np.array([cmd[s][0] for s in stamps])
    g = [input_gain(nom, xi, cap[s], rod[s], 1.0 if ui >= 0 else -1.0, 1e5)
         for xi, s, ui in zip(x, stamps, u, strict=True)]  # fmt: skip
    v = np.array(g) * u
    f_hz, pvy = sg.csd(v[:-1], np.diff(y), fs=1000.0, nperseg=4096)
    _, pvv = sg.welch(v[:-1], fs=1000.0, nperseg=4096)
    return f_hz, pvy / pvv


@pytest.fixture(scope="module")
def chirp_bag(tmp_path_factory):
    """A 40 s spool chirp on the locked SIL piston, recorded by the experiment node."""
    from hydro_bringup.experiments.excite import run_experiment

    return run_experiment(tmp_path_factory.mktemp("exp") / "chirp", "chirp", True).bag


def test_fit_from_the_experiment_bag_matches_the_built_in_chirp(chirp_bag, builtin, ident, capsys):
    """u1 and u3 from the bag alone within 10 % of the built-in chirp (same plant)."""
    sim = builtin[0]
    overlay = ident / "fit.yaml"
    report = ident / "report"
    args = ["identify", str(chirp_bag), "--out", str(overlay), "--report", str(report), "--json"]
    assert main(args) == 0
    bag = json.loads(capsys.readouterr().out)
    assert bag["u1"] == pytest.approx(sim["u1"], rel=0.10)
    assert bag["u3"] == pytest.approx(sim["u3"], rel=0.10)
    lo, hi = bag["ci95"]["u3"]
    assert lo < bag["u3"] < hi and hi - lo < 0.2 * bag["u3"]
    assert bag["mean_coherence_in_band"] > 0.95 and bag["nrmse_time"] > 0.8
    assert (report / "identify_bode.png").stat().st_size > 10_000
    assert "95 % interval" in (report / "identify.md").read_text()
    # printed as MATLAB's compare reports a fit: 100 (1 - NRMSE) %, from the JSON's 1 - NRMSE
    assert main([*args[:-1], "--overwrite"]) == 0
    said = " ".join(capsys.readouterr().err.split())
    assert f"fit in time {100 * bag['nrmse_time']:.1f} % (100 (1 - NRMSE)" in said
    assert "NRMSE fit" not in said


def test_identify_sim_runs_the_chirp_experiment_then_fits_its_bag(builtin, tmp_path, capsys):
    """`--sim` is `hydro experiment chirp` on the SIL graph, then `hydro identify` on its bag:
    the same figures as fitting that bag by hand, within 10 % of the built-in chirp."""
    import yaml
    from mcap.reader import make_reader

    from hydro_runtime.topics import VALVE_COMMAND

    out = tmp_path / "sim"
    assert main(["identify", "--sim", "--duration", "20", "--json", "--out", str(out)]) == 0
    sim = json.loads(capsys.readouterr().out)
    bag = out / "chirp" / "bag"
    assert sim["bags"] == [str(bag)] and sim["locked"] == [True]
    exp = json.loads((out / "chirp" / "experiment.json").read_text())
    assert exp["experiment"] == "chirp" and exp["excitation_s"] == 20.0 and exp["finished"]
    n = 0
    for split in bag.glob("*.mcap"):  # the recorder splits the bag by size
        with split.open("rb") as f:
            n += sum(1 for _ in make_reader(f).iter_messages(topics=[VALVE_COMMAND.name]))
    assert n >= 20_000  # a command per sample of the 20 s chirp, read by the mcap library
    # the fitted factor describes that bag: its v -> C_f response, estimated here from the
    # bag alone (mcap reader, Welch), within 10 % over 2-10 Hz (the first-order factor with
    # a leak pole misses the SIL's magnitude by up to 9 % at 2 Hz: docs/commissioning.md)
    f_hz, h = _response_of(bag)
    band = (f_hz >= 2.0) & (f_hz <= 10.0)
    model = factor_response(f_hz[band], sim["u1"], sim["u2"], sim["u3"], sim["leak_rate_1_s"],
                            sim["rate_hz"])  # fmt: skip
    assert np.abs(h[band]) == pytest.approx(np.abs(model), rel=0.10)
    overlay = yaml.safe_load((out / "fit.yaml").read_text())["force_servo"]["ros__parameters"]
    assert overlay["u3"] == pytest.approx(sim["u3"], rel=1e-5)
    ref = builtin[0]
    assert sim["u1"] == pytest.approx(ref["u1"], rel=0.10)
    assert sim["u3"] == pytest.approx(ref["u3"], rel=0.10)
    assert (out / "identify_bode.png").stat().st_size > 10_000
    assert "95 % interval" in (out / "identify.md").read_text()


def test_identify_sim_refuses_what_it_cannot_do(tmp_path, capsys):
    out = tmp_path / "x"
    # the graph runs at its own rate_hz: --rate-hz belongs to the built-in chirp
    assert main(["identify", "--sim", "--rate-hz", "10000", "--out", str(out)]) == 2
    assert "--builtin" in capsys.readouterr().err
    assert main(["identify", "--sim", "some/bag", "--out", str(out)]) == 2
    assert "not both" in capsys.readouterr().err
    assert main(["identify", "--out", str(out)]) == 2
    assert main(["identify", "--sim", "--builtin", "--balance", "--out", str(out)]) == 2
    assert "--balance" in capsys.readouterr().err
    assert not out.exists()  # nothing written by a refused command
    out.mkdir()
    (out / "keep.txt").write_text("x")
    assert main(["identify", "--sim", "--out", str(out)]) == 2  # not empty, no --overwrite
    assert (out / "keep.txt").read_text() == "x"


def test_the_overlay_holds_only_the_identified_keys_and_loads_as_params(chirp_bag, ident):
    import yaml

    from hydro_bringup.experiments.fit_bag import OVERLAY_NODES
    from hydro_bringup.setups import load_setup

    overlay = ident / "overlay.yaml"
    assert main(["identify", str(chirp_bag), "--out", str(overlay)]) == 0
    text = overlay.read_text()
    doc = yaml.safe_load(text)
    # only the controllers' sections: the plant's own values are the SIL's truth
    assert set(doc) == set(OVERLAY_NODES) and "plant_sim" not in doc
    # a locked bag alone: b and Cc are not separated; u2 is not resolved at 1 kHz (its
    # zero is above Nyquist): both left out, and said so
    for node in OVERLAY_NODES:
        assert set(doc[node]["ros__parameters"]) == {"u1_s", "u3"}
    assert "u2: not identified" in text and "not separated" in text
    assert str(chirp_bag) in text and "95 % CI [" in text
    setup = load_setup(None)  # config/rig.yaml
    layered = load_setup([setup.path, overlay])
    fitted = doc["force_servo"]["ros__parameters"]
    assert layered.values["force_servo"]["u3"] == pytest.approx(fitted["u3"])
    assert layered.values["balancer"]["u1_s"] == pytest.approx(fitted["u1_s"])
    assert layered.values["plant_sim"]["u3"] == setup.values["plant_sim"]["u3"]


def _truth(values):
    """The SIL plant's true b+-, Cc+- (Table II x valve_flow_gain_scale)."""
    scale = values["valve_flow_gain_scale"]
    return {
        "cap_bulk_modulus_pa": values["cap_bulk_modulus_pa"],
        "rod_bulk_modulus_pa": values["rod_bulk_modulus_pa"],
        "cap_flow_gain": values["cap_flow_gain"] * scale,
        "rod_flow_gain": values["rod_flow_gain"] * scale,
    }


def _assert_follows(identified, truth):
    for key in ("cap_bulk_modulus_pa", "rod_bulk_modulus_pa"):
        assert identified[key] == pytest.approx(truth[key], rel=0.10), key
    for key in ("cap_flow_gain", "rod_flow_gain"):
        assert identified[key] == pytest.approx(truth[key], rel=0.05), key


@pytest.fixture(scope="module")
def balance_bag(tmp_path_factory):
    """The pendulum catch on a free piston, inside the experiment's envelope."""
    from hydro_bringup.experiments.excite import run_experiment

    res = run_experiment(tmp_path_factory.mktemp("exp") / "balance", "balance")
    assert not res.report["aborted"] and not res.report["lock_piston"]
    assert res.report["mode"] == "watch"
    return res.bag


def test_a_locked_and_a_moving_bag_give_b_and_cc_of_the_sil(
    chirp_bag, balance_bag, ident, capsys, setup
):
    overlay = ident / "both.yaml"
    report = ident / "both"
    args = ["identify", str(chirp_bag), str(balance_bag), "--out", str(overlay)]
    assert main([*args, "--report", str(report), "--json"]) == 0
    got = json.loads(capsys.readouterr().out)
    assert got["locked"] == [True, False]
    _assert_follows(got["identified"], _truth(setup.values["plant_sim"]))
    # against the identified chambers the flow gain is explained: u3 falls towards 1
    assert got["eq8_against"] == "identified"
    assert 1.0 < got["u3"] < 0.9 * setup.nominal.u3
    assert (report / "identify_chambers.png").stat().st_size > 10_000
    assert "cap_bulk_modulus_pa" in (report / "identify.md").read_text()
    assert "cap_flow_gain" in overlay.read_text()


def test_the_fit_follows_a_perturbed_plant_and_the_overlay_is_consistent(
    ident, capsys, setup, tmp_path
):
    """b+ and the flow gain changed on the plant only: the fit finds the plant's values; a
    chirp with the overlay applied re-identifies u3 as the one-pass fit did (near 1)."""
    from hydro_bringup.experiments.excite import run_experiment

    plant = {"cap_bulk_modulus_pa": 1.12e8, "valve_flow_gain_scale": 1.35}
    ov = {"plant_sim": plant, "experiment": {"excitation_s": 20.0}}
    chirp = run_experiment(tmp_path / "c", "chirp", True, ov).bag
    bal = run_experiment(tmp_path / "b", "balance", False, {"plant_sim": plant}).bag
    overlay = tmp_path / "fit.yaml"
    assert main(["identify", str(chirp), str(bal), "--out", str(overlay), "--json"]) == 0
    got = json.loads(capsys.readouterr().out)
    _assert_follows(got["identified"], _truth({**setup.values["plant_sim"], **plant}))
    assert main(["identify", str(chirp), "--out", str(tmp_path / "t2.yaml"), "--json"]) == 0
    against_table2 = json.loads(capsys.readouterr().out)
    again = run_experiment(tmp_path / "c2", "chirp", True, ov, [setup.path, overlay]).bag
    assert main(["identify", str(again), "--out", str(tmp_path / "f2.yaml"), "--json"]) == 0
    re_fit = json.loads(capsys.readouterr().out)
    assert re_fit["eq8_against"] == "recorded nominal"
    assert abs(re_fit["u3"] - 1.0) < 0.5 * abs(against_table2["u3"] - 1.0)
    assert re_fit["u3"] == pytest.approx(got["u3"], rel=0.02)


def test_identify_without_an_excitation_bag_says_why(tmp_path, capsys):
    run = tmp_path / "step"
    assert main(["sim", "step", "--duration", "0.3", "--out", str(run)]) == 0
    capsys.readouterr()
    assert main(["identify", str(run / "bag"), "--out", str(tmp_path / "f.yaml")]) == 1
    assert "cannot identify" in capsys.readouterr().err


def test_real_time_stamp_jitter_does_not_bias_the_fit(chirp_bag, balance_bag, monkeypatch):
    """In real time a late cycle is followed by catching up: one long interval, then many a
    little short, so the median interval is short (2 % here); after a long stall the
    emulated rig skips cycles, so the stamps' span is long. The plant advanced one cycle per
    sample throughout: the fit's sample period is the valve side's cycle, and b, Cc and
    eq. (8) are the same as from the even stamps; the skipped cycles are reported."""
    import dataclasses

    import numpy as np

    from hydro_bringup.experiments import fit_bag

    even = fit_bag.fit_bags([chirp_bag, balance_bag])
    load = fit_bag.load_series

    def late(t_s):
        # 2 ms late every 0.1 s, caught up evenly over the next 100 samples; after 5 s a
        # 27 ms stall the valve side did not catch up (the emulated rig skips those cycles)
        return t_s + 2e-3 * (1.0 - np.mod(np.round(t_s * 1e3), 100.0) / 100.0) + 27e-3 * (t_s > 5.0)

    def jittered(bag):
        s = load(bag)
        return dataclasses.replace(s, t_s=late(s.t_s), cmd_t_s=late(s.cmd_t_s))

    monkeypatch.setattr(fit_bag, "load_series", jittered)
    s = jittered(chirp_bag)
    assert np.median(np.diff(s.t_s)) < 0.985e-3  # the median would be 2 % short
    got = fit_bag.fit_bags([chirp_bag, balance_bag])
    for key in ("cap_bulk_modulus_pa", "rod_bulk_modulus_pa", "cap_flow_gain", "rod_flow_gain"):
        assert getattr(got.identified, key) == pytest.approx(
            getattr(even.identified, key), rel=1e-3
        ), key
    assert got.fit.u1 == pytest.approx(even.fit.u1, rel=1e-2)
    assert got.fit.u3 == pytest.approx(even.fit.u3, rel=1e-3)
    assert any("skipped cycles" in n for n in got.notes)
    assert not any("skipped cycles" in n for n in even.notes)
