"""Packaging for hydro_can_driver: an ament_python package that also installs with pip."""

import re
from pathlib import Path

from setuptools import find_packages, setup

#: the version is package.xml's: one version for every hydro package (CHANGELOG.md)
_PACKAGE_XML = (Path(__file__).parent / "package.xml").read_text()
VERSION = re.search(r"<version>([^<]+)</version>", _PACKAGE_XML)[1]

package_name = "hydro_can_driver"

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
    description="CANopen master for the rig's valve and sensors (canopen on python-can), and the emulated CANopen devices.",
    license="Apache-2.0",
    entry_points={
        "hydro.nodes": [
            "rig_emulator = hydro_can_driver.emulator_node:RigEmulatorNode",
            "can_driver = hydro_can_driver.node:CanDriverNode",
            "calibrate = hydro_can_driver.calibration_node:CalibrationNode",
        ],
        "console_scripts": [
            "can_driver = hydro_can_driver.node:main",
            "rig_emulator = hydro_can_driver.emulator_node:main",
            "can_hub = hydro_can_driver.hub:main",
        ],
    },
)
