"""Packaging for hydro_servo: an ament_python package that also installs with pip."""

import re
from pathlib import Path

from setuptools import find_packages, setup

#: the version is package.xml's: one version for every hydro package (CHANGELOG.md)
_PACKAGE_XML = (Path(__file__).parent / "package.xml").read_text()
VERSION = re.search(r"<version>([^<]+)</version>", _PACKAGE_XML)[1]

package_name = "hydro_servo"

setup(
    name=package_name,
    version=VERSION,
    packages=find_packages(include=[package_name, package_name + ".*"]),
    package_data={package_name: ["py.typed"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="hydro rig engineers",
    maintainer_email="rig@hydro.invalid",
    description="Conventional and proposed 2DOF force servos (paper eqs. 8-15) and the servo node.",
    license="Apache-2.0",
    entry_points={
        "hydro.nodes": [
            "force_servo = hydro_servo.node:ServoNode",
            "force_step = hydro_servo.reference:ForceStepNode",
            "experiment = hydro_servo.experiment_node:ExperimentNode",
        ],
        "console_scripts": [
            "force_servo = hydro_servo.node:main",
            "experiment = hydro_servo.experiment_node:main",
        ],
    },
)
