"""``--params`` files layer on config/rig.yaml, as a user writes an overlay."""

from __future__ import annotations

from hydro_bringup.setups import load_setup

from ..conftest import PARAMS


def test_params_files_layer_on_the_rigs_file_unless_the_base_is_none(tmp_path, capsys):
    from hydro_bringup.cli import main

    overlay = tmp_path / "servo.yaml"  # one node's key, as a user writes an overlay
    overlay.write_text("force_servo:\n  ros__parameters:\n    kp_1_s: 7.5\n")
    assert main(["params", "check", "--params", str(overlay)]) == 0
    assert f"ok {PARAMS}, {overlay}" in " ".join(capsys.readouterr().err.split())
    assert main(["params", "check", str(overlay)]) == 0  # the positional file, the same
    capsys.readouterr()
    assert main(["params", "check", "--params-base", "none", str(overlay)]) == 2
    out = " ".join(capsys.readouterr().err.split())
    assert "missing parameter 'rate_hz'" in out
    # named first already: not twice
    from hydro_bringup.setups import on_base

    assert on_base([PARAMS, overlay]) == [PARAMS, overlay]
    assert on_base([overlay]) == [PARAMS, overlay]
    assert load_setup(on_base([overlay])).values["force_servo"]["kp_1_s"] == 7.5
