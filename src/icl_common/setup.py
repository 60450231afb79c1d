"""ament_python package icl_common (also pip-installable)."""
from glob import glob

from setuptools import find_packages, setup

PACKAGE = "icl_common"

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
    description="Shared topic names, process helpers and ROS node helpers of icl-ros.",
    license="Apache-2.0",
    entry_points={"console_scripts": []},
)
