"""Packaging for hydro_bringup: an ament_python package that also installs with pip."""

import re
from glob import glob
from os.path import isfile
from pathlib import Path

from setuptools import find_packages, setup

#: the version is package.xml's: one version for every hydro package (CHANGELOG.md)
_PACKAGE_XML = (Path(__file__).parent / "package.xml").read_text()
VERSION = re.search(r"<version>([^<]+)</version>", _PACKAGE_XML)[1]

package_name = "hydro_bringup"

setup(
    name=package_name,
    version=VERSION,
    packages=find_packages(include=[package_name, package_name + ".*"]),
    package_data={package_name: ["py.typed"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/launch", glob("launch/*.launch.py")),
        ("share/" + package_name + "/config", [f for f in glob("config/*") if isfile(f)]),
        ("share/" + package_name + "/config/foxglove", glob("config/foxglove/*.json")),
        ("share/" + package_name + "/config/sweeps", glob("config/sweeps/*.yaml")),
        ("share/" + package_name + "/config/overlays", glob("config/overlays/*.yaml")),
        ("share/" + package_name + "/config/canopen", glob("config/canopen/*.eds")),
        ("share/" + package_name + "/config/security", glob("config/security/*.xml")),
    ],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="hydro rig engineers",
    maintainer_email="rig@hydro.invalid",
    description="Launch files, the hydro CLI, experiments, analysis and plots.",
    license="Apache-2.0",
    entry_points={
        "hydro.nodes": ["viewer = hydro_bringup.viewer.node:ViewerNode"],
        "console_scripts": [
            "hydro = hydro_bringup.console:main",
            "viewer = hydro_bringup.viewer.node:main",
        ],
    },
)
