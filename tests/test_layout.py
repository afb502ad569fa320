"""The package's layout rules, checked by reading its source: a public seam between modules, no
import cycles, NumPy-only jobs that import no JAX, short modules named after what they hold, and
ruff clean. Each rule is what keeps the pipeline readable as it grows (see the README's Layout)."""

import ast
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGE = REPO / "pbrfit"
SOURCES = sorted(PACKAGE.rglob("*.py")) + sorted((REPO / "tests").glob("*.py")) + \
    sorted((REPO / "experiments").glob("*.py"))

#: The modules whose job needs no JAX: importing one must not import it.
NUMPY_ONLY = ["pbrfit.choices", "pbrfit.errors", "pbrfit.files", "pbrfit.conventions", "pbrfit.scene",
              "pbrfit.scenechecks", "pbrfit.material", "pbrfit.ior", "pbrfit.imageio", "pbrfit.result", "pbrfit.report",
              "pbrfit.calibrate", "pbrfit.photos.sphere", "pbrfit.photos.layouts", "pbrfit.table",
              "pbrfit.exports", "pbrfit.edgetint", "pbrfit.roughplastic", "pbrfit.aot", "pbrfit.cli",
              "pbrfit.cli.parser", "pbrfit", "pbrfit.lazy", "pbrfit.tracing", "pbrfit.normals", "pbrfit.maps"]

MAX_LINES = 500


def _module_name(path: Path) -> str:
    parts = path.relative_to(REPO).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _resolve(module: str, node: ast.ImportFrom) -> str:
    """The absolute module an ``import from`` names, from inside ``module``."""
    if node.level == 0:
        return node.module or ""
    package = module.split(".")
    is_package = (PACKAGE.parent / Path(*package) / "__init__.py").exists()
    base = package if is_package else package[:-1]
    base = base[:len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def _imports(path: Path):
    """``(module imported, names, line)`` of every import in the file, at any depth."""
    module = _module_name(path)
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.ImportFrom):
            yield _resolve(module, node), [a.name for a in node.names], node.lineno
        elif isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name, [], node.lineno


def _is_pbrfit(module: str) -> bool:
    return module == "pbrfit" or module.startswith("pbrfit.")


def test_no_module_uses_another_modules_private_names():
    """What another module needs is public: no ``from pbrfit.x import _name`` and no
    ``pbrfit_module._name``, in the package, the tests and the experiments (a test module's
    own helpers count as modules too)."""
    found = []
    local = {p.stem for p in SOURCES if p.parent.name in ("tests", "experiments")}
    for path in SOURCES:
        tree = ast.parse(path.read_text(), str(path))
        modules = set()          # names bound to pbrfit modules in this file
        for module, names, line in _imports(path):
            ours = _is_pbrfit(module) or module in local
            if ours:
                found += [f"{path.relative_to(REPO)}:{line} imports {module}.{n}" for n in names
                          if n.startswith("_") and not n.startswith("__")]
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                modules |= {a.asname or a.name for a in node.names if _is_pbrfit(a.name)}
            elif isinstance(node, ast.ImportFrom) and _is_pbrfit(_resolve(_module_name(path), node)):
                modules |= {a.asname or a.name for a in node.names}
        for node in ast.walk(tree):
            if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name)
                    and node.value.id in modules and node.attr.startswith("_") and not node.attr.startswith("__")):
                found.append(f"{path.relative_to(REPO)}:{node.lineno} uses {node.value.id}.{node.attr}")
    assert not found, "\n".join(found)


def _graph():
    graph = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        module = _module_name(path)
        deps = set()
        for target, names, _ in _imports(path):
            if not _is_pbrfit(target):
                continue
            for name in names or [""]:     # `from . import x` imports the submodule x
                sub = f"{target}.{name}"
                deps.add(sub if (PACKAGE.parent / Path(*sub.split("."))).with_suffix(".py").exists()
                         or (PACKAGE.parent / Path(*sub.split(".")) / "__init__.py").exists() else target)
        graph[module] = deps - {module}
    return graph


def test_imports_have_no_cycles():
    """Imports point one way, including those deferred into functions (a cycle hidden in a
    function is still a cycle of knowledge). A package's modules import their siblings, never
    the package itself, whose ``__init__`` re-exports them."""
    graph = _graph()
    for module, deps in graph.items():
        parent = module.rsplit(".", 1)[0]
        if module.endswith(".__main__"):
            continue                    # `python -m package` runs the package by design
        assert parent == "pbrfit" or parent not in deps, \
            f"{module} imports its own package {parent}; import the sibling module instead"

    state, stack = {}, []

    def visit(m):
        state[m] = "open"
        stack.append(m)
        for d in sorted(graph.get(m, ())):
            if state.get(d) == "open":
                cycle = stack[stack.index(d):] + [d]
                pytest.fail("import cycle: " + " -> ".join(cycle))
            if d not in state and d in graph:
                visit(d)
        stack.pop()
        state[m] = "done"

    for m in sorted(graph):
        if m not in state:
            visit(m)


@pytest.mark.parametrize("module", NUMPY_ONLY)
def test_numpy_only_modules_import_no_jax(module):
    code = f"import sys, {module}; print(sorted(m for m in sys.modules if m.split('.')[0] in ('jax', 'jaxlib')))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]", f"{module} imports {out.stdout.strip()}"


def test_modules_are_short_and_not_named_like_what_they_export():
    """A reader finds one job per module: none over MAX_LINES lines, and none that shares its
    name with a function or class it exports (``import pbrfit.x`` must give the module)."""
    for path in sorted(PACKAGE.rglob("*.py")):
        lines = path.read_text().count("\n")
        assert lines <= MAX_LINES, f"{path.relative_to(REPO)} has {lines} lines; split it"
        if path.stem.startswith("__"):
            continue
        tree = ast.parse(path.read_text())
        public = {n.name for n in tree.body if isinstance(n, (ast.FunctionDef, ast.ClassDef))}
        assert path.stem not in public, f"{path.relative_to(REPO)} defines {path.stem}(); rename one"
    for path in sorted(PACKAGE.rglob("__init__.py")):
        tree = ast.parse(path.read_text())
        exported = {a.asname or a.name for n in tree.body if isinstance(n, ast.ImportFrom) for a in n.names}
        clashes = sorted(exported & {p.stem for p in path.parent.glob("*.py")} - {"__init__"})
        assert not clashes, f"{path.relative_to(REPO)} exports {clashes}, which hide its modules of that name"


def test_ruff_is_clean():
    out = subprocess.run([sys.executable, "-m", "ruff", "check", "--no-cache", "pbrfit", "tests", "experiments"],
                         capture_output=True, text=True, cwd=REPO, timeout=300)
    assert out.returncode == 0, out.stdout + out.stderr


def test_every_pbrfit_import_of_the_tests_and_experiments_exists():
    """A module moved in the package leaves no test or study importing its old name (the
    studies run only in the slow suite, so a stale import would otherwise go unnoticed)."""
    import importlib
    missing = []
    for path in SOURCES:
        if path.parent.name not in ("tests", "experiments"):
            continue
        for module, names, line in _imports(path):
            if not _is_pbrfit(module):
                continue
            try:
                mod = importlib.import_module(module)
            except ImportError as e:
                missing.append(f"{path.relative_to(REPO)}:{line}: {e}")
                continue
            missing += [f"{path.relative_to(REPO)}:{line}: {module} has no {n}" for n in names
                        if not hasattr(mod, n) and importlib.util.find_spec(f"{module}.{n}") is None]
    assert not missing, "\n".join(missing)


def test_a_public_submodule_is_reached_from_a_bare_import():
    """The README writes `pbrfit.aot.enable_caches()` and `pbrfit.conventions.k_ibl`; after a
    bare `import pbrfit` they were "module 'pbrfit' has no attribute 'aot'" (the lazy loader
    served the exported names only). A name that is neither stays an AttributeError."""
    code = ("import pbrfit\n"
            "print(callable(pbrfit.aot.enable_caches), pbrfit.conventions.k_ibl(0.5),\n"
            "      callable(pbrfit.photos.fit_dataset))\n"
            "try:\n    pbrfit.no_such_thing\nexcept AttributeError as e:\n    print(e)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.splitlines() == ["True 0.125 True", "module 'pbrfit' has no attribute 'no_such_thing'"]
