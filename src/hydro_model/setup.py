"""Packaging for hydro_model: an ament_python package that also installs with pip."""

from setuptools import find_packages, setup

package_name = "hydro_model"

setup(
    name=package_name,
    version="0.1.0",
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
    description="Nominal hydraulic cylinder model of the paper (eqs. 1-7): flows, stiffness, Casimir, input gain.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [],
    },
)
