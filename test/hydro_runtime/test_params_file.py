"""Parameter files: every kind of mistake stops start-up with file, key and range named."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from hydro_bringup.setups import load_setup
from hydro_model import ParamError

from ..conftest import PARAMS


def _write(tmp_path: Path, mutate) -> Path:
    data = yaml.safe_load(PARAMS.read_text())
    mutate(data)
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def _plant(d):
    return d["plant_sim"]["ros__parameters"]


def _shared(d):
    return d["/**"]["ros__parameters"]


def test_repo_file_is_valid():
    setup = load_setup(PARAMS)
    assert setup.nominal.cap_area_m2 == pytest.approx(7.0e-4)
    assert setup.plant.hose_length_m == pytest.approx(1.9)


@pytest.mark.parametrize(
    ("mutate", "expect"),
    [
        (lambda d: _plant(d).pop("hose_length_m"), ["missing parameter 'hose_length_m'", "m"]),
        (lambda d: _plant(d).update(hose_lenght_m=1.9), ["unknown parameter", "hose_lenght_m"]),
        (lambda d: _plant(d).update(hose_segments="eight"), ["'hose_segments'", "number"]),
        (lambda d: _plant(d).update(hose_segments=2.5), ["'hose_segments'", "whole number"]),
        (
            lambda d: _shared(d).update(cap_area_m2=-1.0),
            ["'cap_area_m2'", "out of range", "[1e-06"],
        ),
        (lambda d: _shared(d).update(flow_gain_reading="both"), ["flow_gain_reading", "'eq3'"]),
        (lambda d: _plant(d).update(seed=True), ["'seed'", "number"]),
        (lambda d: _shared(d).update(typo_key=1), ["/**", "typo_key"]),
        (lambda d: d.update(servo_x={"ros__parameters": {}}), ["unknown node section 'servo_x'"]),
        (lambda d: d.update(plant_sim={"params": {}}), ["'plant_sim'", "ros__parameters"]),
    ],
)
def test_each_mistake_is_named(tmp_path, mutate, expect):
    path = _write(tmp_path, mutate)
    with pytest.raises(ParamError) as err:
        load_setup(path)
    msg = str(err.value)
    assert str(path) in msg
    for part in expect:
        assert part in msg


def test_malformed_yaml(tmp_path):
    path = tmp_path / "broken.yaml"
    path.write_text("plant_sim:\n  ros__parameters: [unclosed\n")
    with pytest.raises(ParamError, match="not valid YAML"):
        load_setup(path)


def test_nan_is_rejected(tmp_path):
    path = _write(tmp_path, lambda d: _plant(d).update(piston_mass_kg=float("nan")))
    with pytest.raises(ParamError, match="finite"):
        load_setup(path)


def test_missing_file(tmp_path):
    with pytest.raises(ParamError, match="cannot read"):
        load_setup(tmp_path / "nope.yaml")


def test_overrides_are_validated():
    with pytest.raises(ParamError, match="out of range"):
        load_setup(PARAMS, {"plant_sim": {"hose_segments": 0}})
    assert load_setup(PARAMS, {"plant_sim": {"seed": 9}}).plant.seed == 9


# --- the one loader's rules (ParamStack) ---------------------------------------------
def _specs():
    from hydro_model.paramspec import ParamSpec

    return [
        ParamSpec("a", "float", "", "a", default=0.0),
        ParamSpec("b", "float", "", "b", default=0.0),
        ParamSpec("mode", "str", "", "mode", choices=("x", "y"), default="x"),
    ]


def _file(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_stack_rules_files_in_order_patterns_then_sections_then_p(tmp_path):
    from hydro_runtime.params_file import ParamStack

    base = _file(
        tmp_path,
        "base.yaml",
        "/**:\n  ros__parameters: {a: 1.0, b: 1.0, other_nodes_key: 3}\n"
        "servo:\n  ros__parameters: {a: 2.0, mode: y}\n"
        "servo_b:\n  ros__parameters: {b: 5.0}\n",
    )
    overlay = _file(tmp_path, "overlay.yaml", "/**:\n  ros__parameters: {a: 9.0}\n")
    stack = ParamStack.load([base, overlay])
    # a later file's /** beats an earlier file's node section (rcl would not)
    assert stack.for_node("/servo", _specs()) == {"a": 9.0, "b": 1.0, "mode": "y"}
    # a remapped node reads its class's section (extra) and then its own
    got = stack.for_node("/servo_b", _specs(), extra_sections=("servo",))
    assert got == {"a": 9.0, "b": 5.0, "mode": "y"}
    # -p last
    assert stack.for_node("/servo", _specs(), overrides={"a": 4.0})["a"] == 4.0


def test_stack_names_file_node_and_key_of_unknown_keys(tmp_path):
    from hydro_model.paramspec import ParamError
    from hydro_runtime.params_file import ParamStack

    f = _file(tmp_path, "p.yaml", "servo:\n  ros__parameters: {aa: 1.0}\n")
    with pytest.raises(ParamError, match=r"p.yaml \[servo\]: unknown parameter\(s\) 'aa'"):
        ParamStack.load([f]).for_node("/servo", _specs())
    with pytest.raises(ParamError, match=r"-p: unknown parameter\(s\) 'c' of node 'servo'"):
        ParamStack.load([]).for_node("/servo", _specs(), overrides={"c": 1.0})
    g = _file(tmp_path, "w.yaml", "/**:\n  ros__parameters: {typo_key: 1.0}\n")
    with pytest.raises(ParamError, match=r"w.yaml \[/\*\*\]: unknown parameter\(s\) typo_key"):
        ParamStack.load([g]).check_sections({"servo": _specs()})
    h = _file(tmp_path, "s.yaml", "srvo:\n  ros__parameters: {a: 1.0}\n")
    with pytest.raises(ParamError, match="unknown node section 'srvo'"):
        ParamStack.load([h]).check_sections({"servo": _specs()})


@pytest.mark.parametrize(
    ("section", "fqn", "match"),
    [
        ("/**", "/servo", True),
        ("/**", "/rig/servo", True),
        ("/**/servo", "/rig/servo", True),
        ("/rig/*", "/rig/servo", True),
        ("/rig/*", "/servo", False),
        ("servo", "/servo", True),
        ("/**/plant", "/rig/servo", False),
    ],
)
def test_section_matching_like_rcl(section, fqn, match):
    from hydro_runtime.params_file import section_matches

    assert section_matches(section, fqn) is match


def test_a_key_twice_in_one_map_is_an_error_naming_file_and_lines(tmp_path):
    f = tmp_path / "dup.yaml"
    f.write_text("force_servo:\n  ros__parameters:\n    kp_1_s: 5.0\n    kp_1_s: 6.0\n")
    with pytest.raises(ParamError) as err:
        load_setup([PARAMS, f])
    assert str(err.value) == (f"{f}:4:5: not valid YAML: duplicate key 'kp_1_s' (first on line 3)")


def test_a_yaml_error_names_the_file_and_the_line(tmp_path):
    f = tmp_path / "bad.yaml"
    f.write_text("force_servo:\n  ros__parameters:\n    kp_1_s: [1, 2\n")
    with pytest.raises(ParamError, match=rf"^{f}:4:1: not valid YAML: expected ','"):
        load_setup([PARAMS, f])
