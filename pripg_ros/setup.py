"""ament_python package pripg_ros (a library: no executables).
"""

from setuptools import find_packages, setup

package_name = "pripg_ros"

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
    description="The rclpy glue every PriPG-RL node shares: QoS profiles from pripg_core's specs, numpy/pripg_msgs "
    "batch codecs, the entry-point run helper, executors and parameter descriptors, the live markers.",
    license="BSD-3-Clause",
    python_requires=">=3.11",
)
