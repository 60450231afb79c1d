"""ament_python package icl_instruction_node (also pip-installable)."""
from glob import glob

from setuptools import find_packages, setup

PACKAGE = "icl_instruction_node"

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
    description="Instruction parser, curriculum stages, tokeniser and the instruction node.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "instruction_node = icl_instruction_node.ros.instruction_node:main",
        ],
    },
)
