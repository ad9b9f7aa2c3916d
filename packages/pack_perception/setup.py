"""ament_python package pack_perception (also pip-installable: console scripts then land in bin/)."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "pack_perception"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE]),
        ("share/" + PACKAGE, ["package.xml"]),
        ("share/" + PACKAGE + "/launch", glob("launch/*launch.py")),
        ("share/" + PACKAGE + "/config", glob("config/*.yaml")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="Packing Cell Team",
    maintainer_email="dev@packing-cell.local",
    description=(
        "Real point clouds for the packing cell: bag replay, camera drivers, conditioning into the box frame."
    ),
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "camera_node = pack_perception.camera_node:main",
            "record_sim_bag = pack_perception.cli.record_sim_bag:main",
        ],
    },
)
