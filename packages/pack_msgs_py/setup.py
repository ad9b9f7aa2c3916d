"""ament_python package pack_msgs_py (also pip-installable: console scripts then land in bin/)."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "pack_msgs_py"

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
        "Packing cell interface contract: topic/frame names, QoS, PointCloud2 and pose codecs, JSON payloads."
    ),
    license="Apache-2.0",
    entry_points={
        "console_scripts": ["pack_topic = pack_msgs_py.topic_tool:main"],
    },
)
