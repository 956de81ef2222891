"""Packaging for hydro_runtime: an ament_python package that also installs with pip."""

import re
from pathlib import Path

from setuptools import find_packages, setup

#: the version is package.xml's: one version for every hydro package (CHANGELOG.md)
_PACKAGE_XML = (Path(__file__).parent / "package.xml").read_text()
VERSION = re.search(r"<version>([^<]+)</version>", _PACKAGE_XML)[1]

package_name = "hydro_runtime"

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
    description="Node contract, transports (lockstep, Cyclone DDS, rclpy), messages, topics, parameters and rosbag2 MCAP recorder.",
    license="Apache-2.0",
    entry_points={
        "hydro.nodes": [
            "recorder = hydro_runtime.recorder_node:RecorderNode",
        ],
        "console_scripts": [
            "recorder = hydro_runtime.recorder_node:main",
            "hydro_container = hydro_runtime.container:main",
        ],
    },
)
