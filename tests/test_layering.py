"""The layering: each package imports only what it is allowed to (pure core, protocol on it)."""

from __future__ import annotations

import ast
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
STDLIB = set(sys.stdlib_module_names)

ALLOWED = {
    "handover": {"numpy", "scipy", "shapely", "handover"},
    "perception": {"numpy", "scipy", "shapely", "cv2", "onnxruntime", "handover", "perception"},
    "protocol": {"numpy", "msgpack", "handover", "protocol"},
    "analysis": {"numpy", "shapely", "handover", "analysis"},
}
# The onboard agent may use every layer above, but never the simulator or its evaluation (a
# drone's computer runs agent/ without sim_fleet/); only the command line (skyrelay/) sees all.
ONBOARD = {"agent": {"handover", "perception", "protocol", "analysis", "agent"}}
FIRST_PARTY = {*ALLOWED, "agent", "sim_fleet", "skyrelay", "bench"}
ZENOH_ONLY_IN = {"protocol/zenoh_bus.py"}
# Analysis draws in two modules only: the plots (matplotlib) and the dashboard (OpenCV).
ANALYSIS_DRAWING = {"analysis/plots.py": {"matplotlib"}, "analysis/dashboard.py": {"cv2"}}
# Training is dev-time only (the `train` extra): torch and onnx stay inside perception/train/.
TRAINING_ONLY_UNDER = "perception/train/"
# Pure layers must not touch files, clocks, sockets or the environment.
FORBIDDEN_IN_PURE = {"socket", "time", "datetime", "random", "pathlib", "subprocess", "threading"}


def imported_roots(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    roots = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            roots |= {alias.name.split(".")[0] for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            roots.add(node.module.split(".")[0])
    return roots


def test_packages_import_only_their_allowed_dependencies():
    problems = []
    for package, allowed in ALLOWED.items():
        for path in sorted((ROOT / package).rglob("*.py")):
            rel = path.relative_to(ROOT).as_posix()
            extra = {"zenoh"} if rel in ZENOH_ONLY_IN else set()
            extra |= ANALYSIS_DRAWING.get(rel, set())
            if rel.startswith(TRAINING_ONLY_UNDER):
                extra |= {"torch", "onnx"}
            for root in imported_roots(path) - STDLIB - allowed - extra - {"__future__"}:
                problems.append(f"{rel} imports {root}")
    assert not problems, "\n".join(problems)


def test_the_onboard_agent_imports_neither_the_simulator_nor_its_evaluation():
    problems = [
        f"{path.relative_to(ROOT).as_posix()} imports {root}"
        for package, allowed in ONBOARD.items()
        for path in sorted((ROOT / package).rglob("*.py"))
        for root in (imported_roots(path) & FIRST_PARTY) - allowed
    ]
    assert not problems, "\n".join(problems)


def package_graph() -> dict[str, set[str]]:
    """Which first-party packages each one imports (anywhere in its modules)."""
    return {package: {root for path in (ROOT / package).rglob("*.py")
                      for root in imported_roots(path) & FIRST_PARTY} - {package}
            for package in sorted(FIRST_PARTY)}


def test_no_package_imports_one_that_imports_it_back():
    graph = package_graph()

    def reaches(start: str, goal: str, seen: set[str]) -> bool:
        return any(nxt == goal or (nxt not in seen and reaches(nxt, goal, seen | {nxt}))
                   for nxt in graph[start])

    cycles = [package for package in graph if reaches(package, package, {package})]
    assert not cycles, f"package cycles through {cycles}: {graph}"


def module_level_roots(path: Path) -> set[str]:
    """Imports that run when the module is imported (not those inside functions)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    roots = set()
    for node in tree.body:
        if isinstance(node, ast.Import):
            roots |= {alias.name.split(".")[0] for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            roots.add(node.module.split(".")[0])
    return roots


def test_torch_is_never_imported_at_run_time():
    """Only training code imports torch, and the CLI only inside the training command."""
    problems = [
        path.relative_to(ROOT).as_posix()
        for package in sorted(FIRST_PARTY)
        for path in sorted((ROOT / package).rglob("*.py"))
        if "torch" in module_level_roots(path)
        and not path.relative_to(ROOT).as_posix().startswith(TRAINING_ONLY_UNDER)
    ]
    assert not problems, "torch imported at module level: " + ", ".join(problems)


def test_handover_and_analysis_have_no_io():
    problems = [
        f"{path.relative_to(ROOT)} imports {root}"
        for package in ("handover", "analysis")
        for path in sorted((ROOT / package).rglob("*.py"))
        for root in imported_roots(path) & FORBIDDEN_IN_PURE
    ]
    assert not problems, "\n".join(problems)


def test_libsumo_and_pymavlink_stay_in_their_modules():
    allowed = {"libsumo": {"sim_fleet/traffic/sumo.py"},
               "pymavlink": {"sim_fleet/drones/telemetry.py", "agent/mavlink_links.py"}}
    problems = []
    for path in sorted(ROOT.glob("*/**/*.py")):
        rel = path.relative_to(ROOT).as_posix()
        if rel.startswith((".venv", "tests/", "bench/")):
            continue
        for module, places in allowed.items():
            if module in imported_roots(path) and rel not in places:
                problems.append(f"{rel} imports {module}")
    assert not problems, "\n".join(problems)
