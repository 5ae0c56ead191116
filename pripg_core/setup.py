"""ament_python package pripg_core (a library: no executables).
"""

from setuptools import find_packages, setup

package_name = "pripg_core"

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
    description="What every PriPG-RL package shares, with no rclpy: the arena, world/body frames, the task (reward, termination, action box, goal), the privileged-state record, the topic names and QoS choices as plain data, and the C build helper.",
    license="BSD-3-Clause",
    python_requires=">=3.11",
)
