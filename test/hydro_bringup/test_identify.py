"""Identification of the SIL plant (issue acceptance: u1 within 30 %, u3 within 15 %)."""

from __future__ import annotations

import json

import pytest

from hydro_bringup.cli import main


@pytest.fixture(scope="module")
def ident(tmp_path_factory):
    out = tmp_path_factory.mktemp("ident")
    return out


def test_identify_sim_json(ident, capsys, nominal):
    assert main(["identify", "--sim", "--json", "--out", str(ident)]) == 0
    result = json.loads(capsys.readouterr().out)
    for key in ("u1", "u2", "u3", "sample_rate_hz"):
        assert key in result
    assert result["sample_rate_hz"] == 1000.0
    assert result["u1"] == pytest.approx(nominal.u1_s, rel=0.30)
    assert result["u3"] == pytest.approx(nominal.u3, rel=0.15)
    # u2's zero lies at 2 kHz, above the 500 Hz Nyquist frequency: the fit ends on its
    # lower bound (README, "Plant model"); a plant change that resolves it must say so there
    assert result["u2"] == pytest.approx(1e-4, rel=1e-3)
    assert (ident / "identify_bode.png").stat().st_size > 10_000


def test_identify_table_output(ident, capsys):
    assert main(["identify", "--sim", "--duration", "20", "--out", str(ident / "t")]) == 0
    out = capsys.readouterr().out
    assert "Table II" in out and "u3" in out


def test_uncalibrated_hose_misses_table2(ident, capsys, nominal):
    """Steady laminar friction alone does not reproduce u1: the calibration matters."""
    args = [
        "identify",
        "--sim",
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


@pytest.fixture(scope="module")
def chirp_bag(tmp_path_factory):
    """A 40 s spool chirp on the locked SIL piston, recorded by the experiment node."""
    from hydro_bringup.experiments.excite import run_experiment

    return run_experiment(tmp_path_factory.mktemp("exp") / "chirp", "chirp", True).bag


def test_fit_from_the_experiment_bag_matches_the_built_in_chirp(chirp_bag, ident, capsys):
    """u1 and u3 from the bag alone within 10 % of `hydro identify --sim` (same plant)."""
    assert main(["identify", "--sim", "--json", "--out", str(ident / "sim")]) == 0
    sim = json.loads(capsys.readouterr().out)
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


def test_the_overlay_holds_only_the_identified_keys_and_loads_as_params(chirp_bag, ident):
    import yaml

    from hydro_bringup.setups import load_setup

    overlay = ident / "overlay.yaml"
    assert main(["identify", str(chirp_bag), "--out", str(overlay)]) == 0
    text = overlay.read_text()
    doc = yaml.safe_load(text)
    # u2 is not resolved at 1 kHz (its zero is above Nyquist): left out, and said so
    assert set(doc) == {"/**"} and set(doc["/**"]["ros__parameters"]) == {"u1_s", "u3"}
    assert "u2: not identified" in text
    assert str(chirp_bag) in text and "95 % CI [" in text
    setup = load_setup(None)  # config/rig.yaml
    layered = load_setup([setup.path, overlay])
    fitted = doc["/**"]["ros__parameters"]
    assert layered.values["force_servo"]["u3"] == pytest.approx(fitted["u3"])
    assert layered.nominal.u1_s == pytest.approx(fitted["u1_s"])


def test_identify_without_an_excitation_bag_says_why(tmp_path, capsys):
    run = tmp_path / "step"
    assert main(["sim", "step", "--duration", "0.3", "--out", str(run)]) == 0
    capsys.readouterr()
    assert main(["identify", str(run / "bag"), "--out", str(tmp_path / "f.yaml")]) == 1
    assert "cannot identify" in capsys.readouterr().err
