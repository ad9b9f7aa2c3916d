"""ament_python package pack_affordance (also pip-installable: console scripts then land in bin/)."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "pack_affordance"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    package_data={PACKAGE: ["checkpoints/*.pt", "checkpoints/*.pt.sha256", "checkpoints/*.md"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE]),
        ("share/" + PACKAGE, ["package.xml"]),
        ("share/" + PACKAGE + "/config", glob("config/*.yaml")),
        ("share/" + PACKAGE + "/checkpoints", glob(PACKAGE + "/checkpoints/*")),
    ],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="Packing Cell Team",
    maintainer_email="dev@packing-cell.local",
    description=(
        "Learned object-object affordance for placement: model, training, inference and the affordance node."
    ),
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "train_affordance = pack_affordance.cli.train:main",
            "predict_affordance = pack_affordance.cli.predict:main",
            "validate_affordance = pack_affordance.cli.validate:main",
            "affordance_node = pack_affordance.affordance_node:main",
        ],
    },
)
