"""ament_python package pack_sim (also pip-installable: console scripts then land in bin/)."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "pack_sim"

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
        "SAPIEN 3 packing world: carton box, item catalogue, camera, placement trials, scene generation."
    ),
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "build_scene = pack_sim.cli.build_scene:main",
            "run_trial = pack_sim.cli.run_trial:main",
            "generate_data = pack_sim.cli.generate_data:main",
            "dataset_stats = pack_sim.cli.dataset_stats:main",
            "sim_node = pack_sim.sim_node:main",
        ],
    },
)
