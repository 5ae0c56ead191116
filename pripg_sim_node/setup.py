"""ament_python package pripg_sim_node.

Executables are the files in scripts/, installed to lib/pripg_sim_node/ (where `ros2 run` looks) by
data_files, so that pip (which ignores setup.cfg's install_scripts) and colcon lay the package
out the same way.
"""

from glob import glob

from setuptools import find_packages, setup

package_name = "pripg_sim_node"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test", "tests"]),
    package_data={package_name: ["csrc/*.c"]},  # the compiled tick's source (go2_tick.py)
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("lib/" + package_name, sorted(glob("scripts/*"))),
    ],
    install_requires=["setuptools"],
    extras_require={"test": ["pytest"]},  # colcon test runs test/ with pytest
    zip_safe=False,
    maintainer="PriPG-RL maintainers",
    maintainer_email="maintainers@pripg-rl.org",
    description="MuJoCo Go2 arena simulator of PriPG-RL: batched learner observations on public topics, planner state and arena geometry on privileged topics; Go2 stand-in for deployment tests.",
    license="BSD-3-Clause",
    python_requires=">=3.11",
)
