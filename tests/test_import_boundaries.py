"""The package layout's import rules, checked from the source (ast), not by convention.

- pripg_core imports no rclpy and no other PriPG-RL package: it is what every package shares.
- The planner and deploy packages never import the simulator package; in the learner only the
  composition roots (the entry modules that wire env, planner and learner together) may import
  the simulator or the planner package.
- The learner's algorithms/, modules/ and storage/ folders import no rclpy, no ROS message
  package and no sim or planner package (the algorithms without ROS); the deploy package takes
  only modules/ from the learner.
- Only the recording and replay paths import pripg_bag.
- Every package's package.xml declares exactly the ROS packages and rosdep keys it imports, and
  every PyPI-only import is pinned in requirements.txt.
"""

from __future__ import annotations

import ast
import re
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ["pripg_core", "pripg_ros", "pripg_bag", "pripg_cli", "pripg_sim_node", "pripg_planner_node",
            "pripg_learner_node", "pripg_deploy_node"]

# ROS packages (exec_depend by name) that Python code imports as modules of the same name.
ROS_MODULES = {"rclpy", "std_msgs", "geometry_msgs", "nav_msgs", "sensor_msgs", "visualization_msgs",
               "builtin_interfaces", "rcl_interfaces", "rosidl_runtime_py", "rosbag2_py", "ament_index_python",
               "unitree_api", "unitree_go", "lifecycle_msgs", "mocap4r2_msgs", "pripg_msgs", *PACKAGES}
# Python modules with a rosdep key of their own.
ROSDEP_KEYS = {"numpy": "python3-numpy", "scipy": "python3-scipy", "matplotlib": "python3-matplotlib",
               "yaml": "python3-yaml", "ruamel": "python3-ruamel.yaml"}
# Python modules without a rosdep key on Ubuntu 24.04: PyPI only, pinned in requirements.txt.
PYPI_ONLY = {"torch": "torch", "mujoco": "mujoco", "onnxruntime": "onnxruntime", "osqp": "osqp",
             "gymnasium": "gymnasium", "rosbags": "rosbags", "mcap": "mcap", "tqdm": "tqdm", "ray": "ray",
             "imageio": "imageio", "imageio_ffmpeg": "imageio-ffmpeg", "PIL": "pillow", "onnx": "onnx"}

# Imported only when present, never declared: pripg_cli hands over to a real install's ros2cli.
OPTIONAL = {"ros2cli"}

# Learner modules that wire the env, planner and learner together (and so may import them).
LEARNER_COMPOSITION_ROOTS = {"train_node.py", "evaluate_node.py"}
# The recording and replay paths: the only importers of pripg_bag.
BAG_IMPORTERS = {("pripg_learner_node", "train_node.py"),
                 ("pripg_deploy_node", "runtime.py"),
                 ("pripg_cli", "bag.py")}


def _dotted_imports(path: Path, pkg: str) -> set[str]:
    """Dotted modules a source file imports (function-level imports included; relative imports
    resolved against the file's place in `pkg`)."""
    here = [pkg, *path.relative_to(REPO / pkg / pkg).parent.parts]
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = here[:len(here) - node.level + 1] if node.level else []
            module = ".".join([*base, *([node.module] if node.module else [])])
            names.add(module)
            names.update(f"{module}.{alias.name}" for alias in node.names)  # `from pkg import module`
    return names


def _modules(pkg: str) -> dict[str, set[str]]:
    """Top-level modules each source file of `pkg` imports (function-level imports included)."""
    return {str(path.relative_to(REPO / pkg / pkg)): {n.split(".")[0] for n in _dotted_imports(path, pkg)} - {pkg}
            for path in sorted((REPO / pkg / pkg).rglob("*.py"))}


def _launch_uses(pkg: str) -> set[str]:
    """What the package's launch files need: ros2launch (`ros2 launch` on a real install), and
    every package whose node they start or whose share folder they read."""
    files = sorted((REPO / pkg / "launch").glob("*.launch.xml"))
    used = {"ros2launch"} if files else set()
    for path in files:
        root = ET.parse(path).getroot()
        used.update(node.get("pkg") for node in root.iter("node"))
        used.update(re.findall(r"\$\(find-pkg-share (\w+)\)", path.read_text()))
    return used - {pkg}


def _run_time_uses(pkg: str) -> set[str]:
    """Project packages that `pkg` uses without importing them: a node it starts by package name
    (a string literal equal to the name), an env it makes by Gymnasium id ("pkg:Env-v0"), or what
    its launch files start and read."""
    used: set[str] = _launch_uses(pkg)
    for path in (REPO / pkg / pkg).rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Constant) and isinstance(node.value, str):
                name = node.value.split(":", 1)[0]
                if name in PACKAGES and name != pkg and (node.value == name or ":" in node.value):
                    used.add(name)
    return used


def _declared(pkg: str) -> set[str]:
    root = ET.parse(REPO / pkg / "package.xml").getroot()
    return {e.text.strip() for tag in ("depend", "exec_depend") for e in root.iter(tag)}


def _dependency_of(module: str) -> str | None:
    """The package.xml key a module needs; None for the standard library and PyPI-only modules."""
    if module in ROS_MODULES:
        return module
    if module in ROSDEP_KEYS:
        return ROSDEP_KEYS[module]
    return None


def _classify_unknown(module: str) -> bool:
    return (module in sys.stdlib_module_names or module == "__future__" or module in ROS_MODULES or module in OPTIONAL
            or module in ROSDEP_KEYS or module in PYPI_ONLY)


@pytest.mark.parametrize("pkg", PACKAGES)
def test_package_xml_declares_exactly_what_the_package_imports(pkg):
    imported = set().union(*_modules(pkg).values())
    unknown = sorted(m for m in imported if not _classify_unknown(m))
    assert not unknown, f"{pkg} imports {unknown}: classify them in this test (ROS package, rosdep key or PyPI)"
    needed = {d for d in map(_dependency_of, imported) if d} | _run_time_uses(pkg)
    declared = _declared(pkg)
    assert needed <= declared, f"{pkg}/package.xml lacks {sorted(needed - declared)}"
    assert declared <= needed, f"{pkg}/package.xml declares {sorted(declared - needed)}, which it never imports"


def test_every_pypi_only_import_is_pinned_in_requirements():
    pinned = {re.split(r"[=<>\[ ;]", line, maxsplit=1)[0].lower()
              for line in (REPO / "requirements.txt").read_text().splitlines() if "==" in line}
    for pkg in PACKAGES:
        for module in set().union(*_modules(pkg).values()) & set(PYPI_ONLY):
            assert PYPI_ONLY[module].lower() in pinned, f"{pkg} imports {module}: pin {PYPI_ONLY[module]} in requirements.txt"


def test_core_imports_no_rclpy_and_no_other_project_package():
    for source, names in _modules("pripg_core").items():
        assert not names & (ROS_MODULES - {"pripg_core"}), f"pripg_core/{source} imports {sorted(names & ROS_MODULES)}"


@pytest.mark.parametrize("pkg", ["pripg_planner_node", "pripg_deploy_node", "pripg_ros", "pripg_bag"])
def test_only_the_sim_package_and_composition_roots_import_the_simulator(pkg):
    for source, names in _modules(pkg).items():
        assert "pripg_sim_node" not in names, f"{pkg}/{source} imports pripg_sim_node"


def test_learner_algorithm_modules_import_neither_simulator_nor_planner():
    for source, names in _modules("pripg_learner_node").items():
        if Path(source).name in LEARNER_COMPOSITION_ROOTS:
            continue
        bad = names & {"pripg_sim_node", "pripg_planner_node"}
        assert not bad, f"pripg_learner_node/{source} imports {sorted(bad)}: only {sorted(LEARNER_COMPOSITION_ROOTS)} may"


# The learner's folders that hold the algorithms without ROS, and what they may not import.
LEARNER_PURE_FOLDERS = ("algorithms", "modules", "storage")
NOT_IN_PURE_FOLDERS = {"rclpy", "pripg_ros", "pripg_msgs", "pripg_bag", "pripg_sim_node", "pripg_planner_node"}


@pytest.mark.parametrize("folder", LEARNER_PURE_FOLDERS)
def test_learner_algorithms_modules_and_storage_import_no_ros(folder):
    root = REPO / "pripg_learner_node" / "pripg_learner_node"
    files = sorted((root / folder).rglob("*.py"))
    assert files, f"pripg_learner_node/{folder}/ is empty"
    for path in files:
        names = _dotted_imports(path, "pripg_learner_node")
        bad = {n.split(".")[0] for n in names} & NOT_IN_PURE_FOLDERS
        assert not bad, f"pripg_learner_node/{path.relative_to(root)} imports {sorted(bad)}"
        inside = {n.split(".")[1] for n in names if n.startswith("pripg_learner_node.") and n.count(".") >= 1}
        upward = inside - {*LEARNER_PURE_FOLDERS, "config"}
        assert not upward, (f"pripg_learner_node/{path.relative_to(root)} imports the learner's "
                            f"{sorted(upward)}: algorithms/, modules/ and storage/ take only each other and config")


def test_deploy_takes_only_the_learners_modules():
    for path in sorted((REPO / "pripg_deploy_node" / "pripg_deploy_node").rglob("*.py")):
        used = {n for n in _dotted_imports(path, "pripg_deploy_node") if n.startswith("pripg_learner_node")}
        bad = {n for n in used if not n.startswith("pripg_learner_node.modules")}
        assert not bad, f"pripg_deploy_node/{path.name} imports {sorted(bad)}: the deploy node takes only modules/"


def test_only_recording_and_replay_paths_import_pripg_bag():
    for pkg in PACKAGES:
        if pkg == "pripg_bag":
            continue
        for source, names in _modules(pkg).items():
            if "pripg_bag" in names:
                assert (pkg, Path(source).name) in BAG_IMPORTERS, f"{pkg}/{source} imports pripg_bag"


def test_the_rules_catch_a_violation(tmp_path, monkeypatch):
    """The checks above read real imports: a planted import of the simulator is found."""
    fake = tmp_path / "pripg_planner_node" / "pripg_planner_node"
    fake.mkdir(parents=True)
    (fake / "leak.py").write_text("def f():\n    from pripg_sim_node.vector_env import make_vector_env\n")
    monkeypatch.setattr(sys.modules[__name__], "REPO", tmp_path)
    with pytest.raises(AssertionError, match="imports pripg_sim_node"):
        test_only_the_sim_package_and_composition_roots_import_the_simulator("pripg_planner_node")


def test_the_folder_rule_catches_a_planted_violation(tmp_path, monkeypatch):
    """A planted rclpy import (and an import of the runner) in algorithms/ is found."""
    fake = tmp_path / "pripg_learner_node" / "pripg_learner_node"
    for folder in LEARNER_PURE_FOLDERS:
        (fake / folder).mkdir(parents=True)
        (fake / folder / "ok.py").write_text("from pripg_learner_node.config import RunConfig\n")
    (fake / "algorithms" / "leak.py").write_text("def f():\n    import rclpy\n")
    monkeypatch.setattr(sys.modules[__name__], "REPO", tmp_path)
    with pytest.raises(AssertionError, match=r"algorithms/leak.py imports \['rclpy'\]"):
        test_learner_algorithms_modules_and_storage_import_no_ros("algorithms")
    (fake / "algorithms" / "leak.py").write_text("from ..runners import runner\n")
    with pytest.raises(AssertionError, match="imports the learner's \\['runners'\\]"):
        test_learner_algorithms_modules_and_storage_import_no_ros("algorithms")
