"""ROS packaging checked without ROS: package.xml, setup.cfg, entry points, launch files."""

from __future__ import annotations

import ast
import configparser
import importlib
import json
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from hydro_runtime import topics as T

from ..conftest import REPO

PKGS = sorted(p.name for p in (REPO / "src").iterdir() if (p / "package.xml").is_file())


def _setup_kwargs(pkg: str) -> dict:
    tree = ast.parse((REPO / "src" / pkg / "setup.py").read_text())
    call = next(
        n
        for n in ast.walk(tree)
        if isinstance(n, ast.Call) and getattr(n.func, "id", "") == "setup"
    )
    return {kw.arg: kw.value for kw in call.keywords}


def _console_scripts(pkg: str) -> dict[str, str]:
    eps = ast.literal_eval(_setup_kwargs(pkg)["entry_points"])
    return dict(re.split(r"\s*=\s*", e) for e in eps.get("console_scripts", []))


def _hydro_imports(pkg: str) -> set[str]:
    found = set()
    for f in (REPO / "src" / pkg / pkg).rglob("*.py"):
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                found.add(node.module.split(".")[0])
            elif isinstance(node, ast.Import):
                found.update(a.name.split(".")[0] for a in node.names)
    return {m for m in found if m.startswith("hydro_") and m != pkg}


def test_all_seven_packages():
    assert PKGS == [
        "hydro_bringup",
        "hydro_can_driver",
        "hydro_model",
        "hydro_pendulum",
        "hydro_plant_sim",
        "hydro_runtime",
        "hydro_servo",
    ]


@pytest.mark.parametrize("pkg", PKGS)
def test_package_xml_format3_with_imported_deps(pkg):
    root = ET.parse(REPO / "src" / pkg / "package.xml").getroot()
    assert root.tag == "package" and root.get("format") == "3"
    assert root.findtext("name") == pkg
    for tag in ("version", "description", "maintainer", "license"):
        assert (root.findtext(tag) or "").strip(), tag
    assert root.find("maintainer").get("email")
    assert root.findtext("buildtool_depend") == "ament_python"
    assert root.find("export").findtext("build_type") == "ament_python"
    deps = {e.text for e in root if e.tag in ("depend", "exec_depend")}
    assert _hydro_imports(pkg) <= deps, _hydro_imports(pkg) - deps


def test_runtime_declares_every_message_package():
    root = ET.parse(REPO / "src" / "hydro_runtime" / "package.xml").getroot()
    deps = {e.text for e in root if e.tag in ("depend", "exec_depend")}
    used = {t.msgtype.split("/")[0] for t in T.TOPICS} | {"builtin_interfaces"}
    assert used <= deps


@pytest.mark.parametrize("pkg", PKGS)
def test_setup_cfg_and_resource_marker(pkg):
    cfg = configparser.ConfigParser()
    cfg.read(REPO / "src" / pkg / "setup.cfg")
    assert cfg["develop"]["script_dir"] == f"$base/lib/{pkg}"
    assert cfg["install"]["install_scripts"] == f"$base/lib/{pkg}"
    assert (REPO / "src" / pkg / "resource" / pkg).is_file()
    assert (REPO / "src" / pkg / pkg / "py.typed").is_file()


@pytest.mark.parametrize("pkg", PKGS)
def test_entry_points_resolve(pkg):
    for name, target in _console_scripts(pkg).items():
        module, _, attr = target.partition(":")
        assert callable(getattr(importlib.import_module(module), attr)), name


@pytest.mark.parametrize("name", ["sim.launch.py", "rig.launch.py"])
def test_launch_files_compile_and_name_real_executables(name):
    """Static check (the ROS 2 tests run them): the node table of ``ros_launch`` names
    console scripts that exist, and the launch arguments are declared."""
    path = REPO / "src" / "hydro_bringup" / "launch" / name
    common = REPO / "src" / "hydro_bringup" / "hydro_bringup" / "ros_launch.py"
    compile(path.read_text(), str(path), "exec")
    tree = ast.parse(common.read_text())
    table = next(
        n.value
        for n in ast.walk(tree)
        if isinstance(n, ast.Assign) and getattr(n.targets[0], "id", "") == "PACKAGES"
    )
    packages = ast.literal_eval(table)
    for executable, package in packages.items():
        assert executable in _console_scripts(package), (package, executable)
    declared = {
        ast.literal_eval(n.args[0])
        for src in (path, common)
        for n in ast.walk(ast.parse(src.read_text()))
        if isinstance(n, ast.Call) and getattr(n.func, "id", "") == "DeclareLaunchArgument"
    }
    assert {"servo", "params_file", "overlay", "record", "bag"} <= declared
    if name == "rig.launch.py":
        assert {"can_interface", "can_channel", "emulate"} <= declared
    data_files = ast.unparse(_setup_kwargs("hydro_bringup")["data_files"])
    assert "launch/*.launch.py" in data_files and "config/*" in data_files


def test_node_accepts_ros_arguments():
    from hydro_runtime.entry import parse_ros_args

    ros = parse_ros_args(
        [
            "--ros-args",
            "--params-file",
            "a.yaml",
            "-r",
            "__node:=servo2",
            "-r",
            "/valve/command:=/v2",
            "-p",
            "kp_1_s:=12.5",
            "--log-level",
            "info",
        ]
    )
    assert ros.params_files == [Path("a.yaml")] and ros.node_name == "servo2"
    assert ros.remaps == {"/valve/command": "/v2"} and ros.params == {"kp_1_s": 12.5}


def test_one_version_for_every_package_in_package_xml_setup_and_the_changelog():
    """Each package.xml holds the same version, each installed distribution has it (its
    setup.py reads package.xml), `hydro --version` prints it and CHANGELOG.md's newest
    entry is it."""
    import subprocess
    import sys
    from importlib.metadata import version

    from hydro_runtime.version import HYDRO_VERSION

    xml = {p: ET.parse(REPO / "src" / p / "package.xml").getroot().findtext("version")
           for p in PKGS}  # fmt: skip
    assert set(xml.values()) == {HYDRO_VERSION}, xml
    assert {p: version(p) for p in PKGS} == xml  # the installed metadata: `make venv` anew
    for p in PKGS:
        assert _setup_kwargs(p)["version"].id == "VERSION"  # not a literal of its own
    hydro = Path(sys.executable).with_name("hydro")
    out = subprocess.run([str(hydro), "--version"], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == f"hydro {HYDRO_VERSION}"
    newest = re.search(r"^## (\S+)", (REPO / "CHANGELOG.md").read_text(), re.M)
    assert newest is not None and newest[1] == HYDRO_VERSION


def test_every_bag_and_summary_carries_the_version(tmp_path):
    from hydro_bringup.cli import main
    from hydro_runtime.bag import read_custom_data
    from hydro_runtime.version import HYDRO_VERSION

    assert main(["sim", "step", "--out", str(tmp_path / "s")]) == 0
    assert read_custom_data(tmp_path / "s" / "bag")["hydro_version"] == HYDRO_VERSION
    summary = json.loads((tmp_path / "s" / "summary.json").read_text())
    assert summary["hydro_version"] == summary["recorded_with"] == HYDRO_VERSION
