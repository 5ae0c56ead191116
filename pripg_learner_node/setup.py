"""ament_python package pripg_learner_node.

Executables are the files in scripts/, installed to lib/pripg_learner_node/ (where `ros2 run` looks) by
data_files, so that pip (which ignores setup.cfg's install_scripts) and colcon lay the package
out the same way.
"""

from glob import glob

from setuptools import find_packages, setup

package_name = "pripg_learner_node"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test", "tests"]),
    package_data={package_name: ["algorithms/fast/csrc/*.c"]},  # the compiled SAC update's source (algorithms/fast/kernel.py)
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/launch", sorted(glob("launch/*.launch.xml"))),
        ("lib/" + package_name, sorted(glob("scripts/*"))),
        # the repository's config/ (node parameter files, training protocols): train finds the
        # protocols here, and `--params-file $(ros2 pkg prefix ...)/share/.../config/sim.yaml`
        ("share/" + package_name + "/config", sorted(glob("../config/*.yaml"))),
    ],
    install_requires=["setuptools"],
    extras_require={"test": ["pytest"]},  # colcon test runs test/ with pytest
    zip_safe=False,
    maintainer="PriPG-RL maintainers",
    maintainer_email="maintainers@pripg-rl.org",
    description="P2P-SAC learning agent of PriPG-RL and the baselines (SAC, Accelerated SAC, PPO): trains a reactive navigation policy from public observations and planner answers.",
    license="BSD-3-Clause",
    python_requires=">=3.11",
)
