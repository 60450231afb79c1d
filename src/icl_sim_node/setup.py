"""ament_python package icl_sim_node (also pip-installable)."""
from glob import glob

from setuptools import find_packages, setup

PACKAGE = "icl_sim_node"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", glob("config/*.yaml")),
        (f"share/{PACKAGE}/launch", glob("launch/*.py")),
    ],
    package_data={PACKAGE: ["data/*"]},
    include_package_data=True,
    zip_safe=True,
    description="PyBullet kitchen world, tasks, oracle, gymnasium env and the simulation node.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "sim_node = icl_sim_node.ros.sim_node:main",
        ],
    },
)
