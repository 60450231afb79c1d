"""ament_python package icl_policy_node (also pip-installable)."""
from glob import glob

from setuptools import find_packages, setup

PACKAGE = "icl_policy_node"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", glob("config/*.yaml")),
        (f"share/{PACKAGE}/launch", glob("launch/*.py")),
        (f"share/{PACKAGE}/models", glob("models/*.pt")),
    ],
    package_data={PACKAGE: ["data/*"]},
    include_package_data=True,
    zip_safe=True,
    description="Multimodal DQN, incremental curriculum trainer, policy node and ROS-aware trainer.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "policy_node = icl_policy_node.ros.policy_node:main",
            "trainer = icl_policy_node.ros.trainer_node:main",
        ],
    },
)
