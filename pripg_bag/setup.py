"""ament_python package pripg_bag.

Executables are the files in scripts/, installed to lib/pripg_bag/ (where `ros2 run` looks) by
data_files, so that pip (which ignores setup.cfg's install_scripts) and colcon lay the package
out the same way.
"""

from glob import glob

from setuptools import find_packages, setup

package_name = "pripg_bag"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test", "tests"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/launch", sorted(glob("launch/*.launch.xml"))),
        ("lib/" + package_name, sorted(glob("scripts/*"))),
    ],
    install_requires=["setuptools"],
    extras_require={"test": ["pytest"]},  # colcon test runs test/ with pytest
    zip_safe=False,
    maintainer="PriPG-RL maintainers",
    maintainer_email="maintainers@pripg-rl.org",
    description="rosbag2 MCAP recording, replay and reading for PriPG-RL (rosbags): ros2 run pripg_bag "
    "record|replay, and the pip route's ros2 bag info|record|play.",
    license="BSD-3-Clause",
    python_requires=">=3.11",
)
