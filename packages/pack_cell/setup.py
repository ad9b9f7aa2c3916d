"""ament_python package pack_cell (also pip-installable: console scripts then land in bin/)."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "pack_cell"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    package_data={PACKAGE: ["config/*.yaml", "config/*.rviz"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE]),
        ("share/" + PACKAGE, ["package.xml"]),
        ("share/" + PACKAGE + "/launch", glob("launch/*launch.py")),
        ("share/" + PACKAGE + "/config", glob(PACKAGE + "/config/*.yaml") + glob(PACKAGE + "/config/*.rviz")),
    ],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="Packing Cell Team",
    maintainer_email="dev@packing-cell.local",
    description=(
        "The packing cell: placement loop, packer node, order reports, evaluation, bring-up and launch."
    ),
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "packer_node = pack_cell.packer_node:main",
            "pack_cell = pack_cell.bringup:main",
            "pack_order = pack_cell.order_client:main",
            "recorder_node = pack_cell.recorder_node:main",
            "evaluate_affordance = pack_cell.evaluation.cli:main",
        ],
        # data generation (pack_sim) finds the model order packer here, without importing pack_cell
        "pack_sim.order_packers": ["model = pack_cell.order_prefixes:ModelOrderPacker"],
    },
)
