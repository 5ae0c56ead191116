"""The ros_ws colcon workspace lays the ament_python packages out like a real ROS 2 install:
colcon builds them, and `ros2 run` finds every executable from the sourced install space.
(The interface packages use the same CMakeLists that scripts/setup.sh builds into the venv.)"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PY_PACKAGES = ["pripg_core", "pripg_ros", "pripg_bag", "pripg_sim_node", "pripg_planner_node", "pripg_learner_node",
               "pripg_deploy_node"]
COLCON = shutil.which("colcon", path=str(Path(sys.prefix) / "bin")) or shutil.which("colcon")


def test_ros_ws_links_every_package():
    for pkg in ["pripg_msgs", "unitree_api", "unitree_go", "mocap4r2_msgs", *PY_PACKAGES]:
        link = REPO / "ros_ws" / "src" / pkg
        assert (link / "package.xml").is_file(), f"ros_ws/src/{pkg} does not reach the package"


def test_every_package_test_folder_runs_its_part_and_the_parts_cover_the_suite():
    """`colcon test` runs <pkg>/test/test_suite.py, the package's part of tests/ (suite_parts.py):
    every package has one, and every tests/test_*.py file is in exactly one part."""
    from suite_parts import PARTS

    for pkg in [*PY_PACKAGES, "pripg_cli"]:
        suite = REPO / pkg / "test" / "test_suite.py"
        assert suite.is_file(), f"{pkg} has no test/test_suite.py"
        assert f'run_part("{pkg}")' in suite.read_text(), f"{pkg}/test/test_suite.py runs another part"
    assert set(PARTS) == {*PY_PACKAGES, "pripg_cli"}
    listed = [name for names in PARTS.values() for name in names]
    duplicated = sorted({name for name in listed if listed.count(name) > 1})
    assert not duplicated, f"in more than one part of tests/suite_parts.py: {duplicated}"
    files = {p.name for p in (REPO / "tests").glob("test_*.py")}
    assert files - set(listed) == set(), f"in no part of tests/suite_parts.py: {sorted(files - set(listed))}"
    assert set(listed) - files == set(), f"tests/suite_parts.py names missing files: {sorted(set(listed) - files)}"


def test_launch_files_are_installed_by_setup_py():
    """Every package with launch files installs them to share/<pkg>/launch (colcon), which
    scripts/setup.sh links for the pip route."""
    for pkg in PY_PACKAGES:
        if list((REPO / pkg / "launch").glob("*.launch.xml")):
            text = (REPO / pkg / "setup.py").read_text()
            assert '"/launch", sorted(glob("launch/*.launch.xml"))' in text, f"{pkg}/setup.py does not install launch/"
            assert (Path(sys.prefix) / "share" / pkg / "launch").resolve() == (REPO / pkg / "launch").resolve() \
                or not (Path(sys.prefix) / "share" / pkg).is_dir(), f"scripts/setup.sh did not link {pkg}/launch"


def test_executables_are_executable_in_git():
    out = subprocess.run(["git", "ls-files", "-s", "--", *[f"{p}/scripts" for p in PY_PACKAGES]],
                         cwd=REPO, capture_output=True, text=True)
    if out.returncode != 0:
        pytest.skip("not a git checkout")
    modes = {line.split()[-1]: line.split()[0] for line in out.stdout.splitlines()}
    assert modes and all(mode == "100755" for mode in modes.values()), modes


@pytest.mark.skipif(COLCON is None, reason="colcon is not installed")
def test_colcon_build_then_ros2_run(tmp_path):
    env = {**os.environ, "PATH": f"{Path(sys.prefix) / 'bin'}:{os.environ['PATH']}"}
    build = subprocess.run(
        [COLCON, "--log-base", str(tmp_path / "log"), "build", "--packages-ignore", "pripg_msgs", "unitree_api",
         "unitree_go", "mocap4r2_msgs",
         "--build-base", str(tmp_path / "build"), "--install-base", str(tmp_path / "install")],
        cwd=REPO / "ros_ws", env=env, capture_output=True, text=True, timeout=300)
    assert build.returncode == 0, build.stdout[-3000:] + build.stderr[-3000:]
    install = tmp_path / "install"
    for pkg in PY_PACKAGES:
        assert (install / pkg / "share/ament_index/resource_index/packages" / pkg).is_file()
        assert (install / pkg / "share" / pkg / "package.xml").is_file()
    for pkg in ("pripg_learner_node", "pripg_deploy_node", "pripg_bag"):  # launch files, for ros2 launch
        assert {p.name for p in (REPO / pkg / "launch").glob("*.launch.xml")} == \
            {p.name for p in (install / pkg / "share" / pkg / "launch").glob("*.launch.xml")}
    # config/ (node parameter files, training protocols), where `train --config NAME` finds them
    assert {p.name for p in (REPO / "config").glob("*.yaml")} == \
        {p.name for p in (install / "pripg_learner_node/share/pripg_learner_node/config").glob("*.yaml")}
    for pkg, source in (("pripg_sim_node", "csrc/go2_tick.c"),
                        ("pripg_learner_node", "algorithms/fast/csrc/sac_update.c"),
                        ("pripg_planner_node", "fast/csrc/reap.c")):
        # the compiled helpers build from the installed source (c_library.py)
        assert list((install / pkg).glob(f"lib/python3*/site-packages/{pkg}/{source}")), \
            f"{pkg}: {source} is not installed"
    script = (f"source {install}/setup.bash && cd {tmp_path} && "
              "for e in $(ros2 pkg executables | grep -E '^pripg_(bag|sim_node|planner_node|learner_node|deploy_node) '"
              " | tr ' ' ':'); do "
              "ros2 run ${e%%:*} ${e##*:} --help >/dev/null || { echo FAILED $e; exit 1; }; echo OK $e; done")
    run = subprocess.run(["bash", "-c", script], env=env, capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stdout + run.stderr
    ran = {line.split()[1] for line in run.stdout.splitlines() if line.startswith("OK")}
    expected = {f"{p.parent.parent.name}:{p.name}" for p in REPO.glob("pripg_*/scripts/*")}
    assert ran == expected
