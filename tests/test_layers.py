"""The package's layers: every import points down (README "Layout"), the robot side imports nothing heavy, and
`ballu-rt --help` runs on a core install (no extras).

Every ``import`` statement counts, those inside functions too: an import that is deferred is still a
dependency. A package may import its own modules and those of lower layers; two packages of one layer do not
import each other (so there is no circle between packages), and no module imports itself in a circle.
"""

from __future__ import annotations

import ast
import re
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGE = REPO / "python" / "ballu_rt"

#: Lowest first. A module may import modules of lower layers and of its own package.
LAYERS: tuple[tuple[str, ...], ...] = (
    ("errors",),
    ("config",),
    ("bus", "robot"),
    ("model", "node"),
    ("state", "hw"),
    ("control", "estimation"),
    ("analysis",),
    ("sync",),
    ("log", "supervisor", "sim"),
    ("learn", "eval"),
    ("nodes", "envs"),
    ("cli",),
)
LAYER_OF = {pkg: i for i, layer in enumerate(LAYERS) for pkg in layer}
SHARED = {"_core", "__init__"}  # the C++ extension (the bus's core) and the package's version

#: What must never be imported on the robot (a Raspberry Pi Zero 2 W with the core install).
HEAVY = ("torch", "sklearn", "mujoco", "cv2")
#: The robot side: everything that runs on the Pi.
ROBOT_SIDE = ("bus", "node", "state", "control", "estimation", "hw", "sync", "nodes.controller",
              "nodes.estimator",
              "nodes.teleop", "nodes.knee_command", "nodes.sensor_poller", "nodes.servo_driver")
#: Inside the robot side's packages, what runs off-board: the camera tracker (OpenCV; DESIGN.md §1).
OFF_BOARD = ("estimation.camera",)
#: Not in the core install (pyproject's extras): `ballu-rt --help` must not need any of them.
EXTRAS = (*HEAVY, "matplotlib", "mcap", "gymnasium", "imageio", "scipy", "filterpy", "stable_baselines3")


def modules() -> dict[str, Path]:
    out = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(PACKAGE).with_suffix("")
        parts = [p for p in rel.parts if p != "__init__"] or ["__init__"]
        out["ballu_rt." + ".".join(parts) if parts != ["__init__"] else "ballu_rt"] = path
    return out


def imports_of(path: Path, module: str, *, module_level_only: bool = False) -> set[str]:
    """The ballu_rt modules ``path`` imports (absolute names; relative imports resolved): every import
    statement, or only those at module level (what runs when the module is imported)."""
    tree = ast.parse(path.read_text(), str(path))
    nodes = tree.body if module_level_only else list(ast.walk(tree))
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    out: set[str] = set()
    for node in nodes:
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names if a.name.startswith("ballu_rt"))
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - node.level + 1]
                name = ".".join(base + ([node.module] if node.module else []))
            else:
                name = node.module or ""
            if name.startswith("ballu_rt"):
                out.add(name)
                out.update(f"{name}.{a.name}" for a in node.names)  # `from pkg import module`
    return out


def top_package(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "__init__"


def test_every_package_has_a_layer() -> None:
    packages = {top_package(m) for m in modules()} - SHARED
    assert packages <= set(LAYER_OF), f"packages without a layer: {sorted(packages - set(LAYER_OF))}"


def test_imports_point_down() -> None:
    known = modules()
    upward = []
    for module, path in known.items():
        mine = top_package(module)
        for target in imports_of(path, module):
            theirs = top_package(target)
            if theirs in SHARED or theirs == mine or mine in SHARED:
                continue
            if LAYER_OF[theirs] >= LAYER_OF[mine]:
                upward.append(f"{module} imports {target} ({mine}: layer {LAYER_OF[mine]}, {theirs}: layer "
                              f"{LAYER_OF[theirs]})")
    assert not upward, "imports that do not point down:\n" + "\n".join(sorted(upward))


def test_no_module_imports_itself_in_a_circle() -> None:
    """Module-level imports (those that run when a module is imported) form no cycle."""
    known = modules()
    graph = {m: {t for t in imports_of(p, m, module_level_only=True) if t in known and t != m}
             for m, p in known.items()}
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m: str) -> None:
        state[m] = 1
        stack.append(m)
        for t in sorted(graph[m]):
            if state.get(t) == 1:
                raise AssertionError("import cycle: " + " -> ".join([*stack[stack.index(t):], t]))
            if t not in state:
                visit(t)
        stack.pop()
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m)


def test_the_readme_shows_these_layers() -> None:
    """The README's layout section names the same layers in the same order."""
    text = (REPO / "README.md").read_text()
    block = re.search(r"```text\nlayers.*?\n(.*?)```", text, re.S)
    assert block, "README.md needs a ```text block starting with 'layers' in its layout section"
    rows = [line.split("│")[0].strip() if "│" in line else line.split("#")[0].strip()
            for line in block.group(1).splitlines() if line.strip()]
    listed = [tuple(p.strip() for p in re.split(r"[,/]", row) if p.strip()) for row in rows]
    assert tuple(reversed(listed)) == LAYERS, listed


BLOCKER = """
import importlib.abc, sys
class _Blocked(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split('.')[0] in {blocked!r}:
            raise ModuleNotFoundError(f"No module named {{name!r}} (blocked: not in the core install)",
                                      name=name)
        return None
sys.meta_path.insert(0, _Blocked())
"""


def run_blocked(code: str, blocked: tuple[str, ...]) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-c", BLOCKER.format(blocked=set(blocked)) + code],
                          capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize("package", ROBOT_SIDE)
def test_the_robot_side_imports_nothing_heavy(package: str) -> None:
    def off_board(m: str) -> bool:
        return any(m == f"ballu_rt.{o}" or m.startswith(f"ballu_rt.{o}.") for o in OFF_BOARD)

    names = [m for m in modules()
             if (m == f"ballu_rt.{package}" or m.startswith(f"ballu_rt.{package}.")) and not off_board(m)]
    code = ("import sys\n"
            f"for m in {names!r}: __import__(m)\n"
            f"print(','.join(sorted(h for h in {HEAVY!r} if h in sys.modules)))\n")
    res = run_blocked(code, HEAVY)
    assert res.returncode == 0 and res.stdout.strip() == "", res.stderr or res.stdout


def test_cli_help_runs_on_a_core_install() -> None:
    """Every command's --help with the extras unimportable: the CLI imports them only when it runs."""
    code = ("import sys, contextlib, io\n"
            "from ballu_rt.cli import build_parser\n"
            "parser = build_parser()\n"
            "sub = next(a for a in parser._actions if a.__class__.__name__ == '_SubParsersAction')\n"
            "paths = [[]]\n"
            "for name, p in sub.choices.items():\n"
            "    paths.append([name])\n"
            "    for a in p._actions:\n"
            "        if a.__class__.__name__ == '_SubParsersAction':\n"
            "            paths += [[name, s] for s in a.choices]\n"
            "for path in paths:\n"
            "    with contextlib.redirect_stdout(io.StringIO()):\n"
            "        try:\n"
            "            parser.parse_args([*path, '--help'])\n"
            "        except SystemExit as e:\n"
            "            assert e.code == 0, (path, e.code)\n"
            f"print(len(paths), ','.join(sorted(h for h in {EXTRAS!r} if h in sys.modules)))\n")
    res = run_blocked(code, EXTRAS)
    assert res.returncode == 0, res.stderr
    count, loaded = res.stdout.split(" ") if " " in res.stdout else (res.stdout, "")
    assert int(count) > 20 and loaded.strip() == ""
    res = run_blocked("import runpy, sys; sys.argv = ['ballu-rt', '--help']; "
                      "runpy.run_module('ballu_rt.cli', run_name='__main__')", EXTRAS)
    assert res.returncode == 0 and "usage: ballu-rt" in res.stdout, res.stderr
