"""ament_python package pripg_cli: the pip route's `ros2` command (a library; scripts/ros2 runs it)."""

from setuptools import find_packages, setup

package_name = "pripg_cli"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test", "tests"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    install_requires=["setuptools"],
    extras_require={"test": ["pytest"]},  # colcon test runs test/ with pytest
    zip_safe=False,
    maintainer="PriPG-RL maintainers",
    maintainer_email="maintainers@pripg-rl.org",
    description="The pip route's ros2 command (ros2cli is not on PyPI): run, pkg, topic, node, param, bag.",
    license="BSD-3-Clause",
    python_requires=">=3.11",
)
