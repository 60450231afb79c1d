"""ament_python package icl_bringup (also pip-installable)."""
from glob import glob

from setuptools import find_packages, setup

PACKAGE = "icl_bringup"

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
    description="Parameters, launch file, MCAP recorder, instruct CLI, demo runner and the icl command.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "record = icl_bringup.ros.recorder:main",
            "icl = icl_bringup.core.cli:main",
        ],
    },
)
