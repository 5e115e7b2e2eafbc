"""The layers of issue #17, read from the source: nothing imports upwards, no kernel imports another.

    apps (cartpipe.apps, cartpipe.__main__)  may import everything
    kernels (cartpipe.kernels = kernels/)    engine, geometry, stats, their own _private helpers
    engine (cartpipe/*.py, flat)             engine, geometry, stats
    geometry, stats                          geometry, stats (and third-party libraries)

Every ``*.py`` under cartpipe/ and kernels/ is parsed (no import runs), and every import
statement counts, also those inside functions (lazy imports are still dependencies).
Loading kernels by name (the registry's built-in, entry-point and --kernels loading) is
plugin discovery, not an import, and so is not an edge here.
"""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

# Imported only inside the functions that use them by geometry, stats, kernels and the
# engine, so that `cartpipe kernels` (which imports every kernel module for its
# declaration) and `cartpipe --version` stay fast: numpy is cheap, these are not.
HEAVY = ("scipy", "trimesh", "fcpw", "embreex", "manifold3d", "matplotlib", "PIL", "pymeshlab", "triangle",
         "meshpy", "pandas", "distributed", "dask")

# Modules allowed to import a heavy library at the top: none. (The list existed while the
# kernels and geometry were being rewritten; the test below fails on a stale entry.)
PENDING_LAZY: set = set()


def module_files() -> dict:
    """Module name -> file, for every module of cartpipe/ and kernels/ (installed as cartpipe.kernels)."""
    files = {}
    for root, package in ((REPO / "cartpipe", "cartpipe"), (REPO / "kernels", "cartpipe.kernels")):
        for path in sorted(root.rglob("*.py")):
            if "__pycache__" in path.parts:
                continue
            parts = [package, *path.relative_to(root).with_suffix("").parts]
            if parts[-1] == "__init__":
                parts.pop()
            files[".".join(parts)] = path
    return files


MODULES = module_files()
PACKAGES = {name for name, path in MODULES.items() if path.name == "__init__.py"}


def top_level_lazy_names() -> dict:
    """The names ``cartpipe/__init__.py`` hands out on first use, and the module each comes from."""
    tree = ast.parse((REPO / "cartpipe" / "__init__.py").read_text())
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(getattr(t, "id", None) == "_LAZY" for t in node.targets):
            return ast.literal_eval(node.value)
    return {}


LAZY = {**top_level_lazy_names(), "batch": "cartpipe.batch"}


def imports_of(module) -> list:
    """(imported module, line, at module top) for every import statement of ``module`` that names cartpipe or a library."""
    path = MODULES[module]
    tree = ast.parse(path.read_text(), filename=str(path))
    package = module if module in PACKAGES else module.rpartition(".")[0]
    top = {id(node) for node in tree.body}
    found = []
    for node in ast.walk(tree):
        at_top = id(node) in top
        if isinstance(node, ast.Import):
            found += [(alias.name, node.lineno, at_top) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module
            for alias in node.names:
                submodule = f"{target}.{alias.name}"
                if submodule in MODULES:
                    found.append((submodule, node.lineno, at_top))
                elif target == "cartpipe" and alias.name in LAZY:
                    found.append((LAZY[alias.name], node.lineno, at_top))
                else:
                    found.append((target, node.lineno, at_top))
    # Imports guarded at the top (try/except ImportError, if ...) run at import time too; those
    # under `if TYPE_CHECKING:` never run (they still count for the layers, as not at the top).
    for node in tree.body:
        if isinstance(node, ast.If) and ast.unparse(node.test) in ("TYPE_CHECKING", "typing.TYPE_CHECKING"):
            continue
        if isinstance(node, (ast.If, ast.Try)):
            for inner in ast.walk(node):
                if isinstance(inner, (ast.Import, ast.ImportFrom)):
                    names = [a.name for a in inner.names] if isinstance(inner, ast.Import) else [inner.module or ""]
                    found += [(name, inner.lineno, True) for name in names]
    # `kernels.x` was the kernels' name before they became cartpipe.kernels (a checkout still has it on sys.path).
    return [(f"cartpipe.{target}" if target.split(".")[0] == "kernels" else target, line, top)
            for target, line, top in found]


# The names apps had before they moved to cartpipe.apps (the README named them): each
# re-exports its app with a DeprecationWarning, and so belongs to the apps.
MOVED_APPS = {"cartpipe.synth": "cartpipe.apps.synth", "cartpipe.precision_synth": "cartpipe.apps.precision_synth"}


def layer(module) -> str:
    if module in ("cartpipe.__main__", "cartpipe.apps", *MOVED_APPS) or module.startswith("cartpipe.apps."):
        return "apps"  # __main__ is `python -m cartpipe`, the command line
    if module == "cartpipe.kernels" or module.startswith("cartpipe.kernels."):
        return "kernels"
    if module.startswith(("cartpipe.geometry", "cartpipe.stats")):
        return "geometry"
    if module == "cartpipe" or module.startswith("cartpipe."):
        return "engine"
    return "external"


def is_private_kernel_helper(module) -> bool:
    return module.startswith("cartpipe.kernels._")


def violation(source, target) -> str | None:
    """Why ``source`` may not import ``target``, or None when it may."""
    src, dst = layer(source), layer(target)
    if dst == "external" or src == "apps":
        return None
    if dst == "apps":
        return "only apps import apps"
    if src == "geometry" and dst != "geometry":
        return "geometry and stats import nothing of cartpipe but geometry and stats"
    if src == "engine" and dst == "kernels":
        return "the engine does not import kernels"
    if src == "kernels" and dst == "kernels" and target != "cartpipe.kernels" and not is_private_kernel_helper(target):
        return "no kernel imports another kernel (shared code: cartpipe.geometry, or kernels/_support.py)"
    return None


def layer_violations() -> list:
    found = []
    for source in MODULES:
        for target, line, _ in imports_of(source):
            if target.split(".")[0] != "cartpipe":
                continue
            why = violation(source, target)
            if why:
                found.append(f"{MODULES[source].relative_to(REPO)}:{line}: {source} imports {target}: {why}")
    return found


def test_the_walk_sees_every_layer():
    layers = {layer(m) for m in MODULES}
    assert layers == {"apps", "kernels", "geometry", "engine"}
    assert "cartpipe.apps.cli" in MODULES and "cartpipe.kernels.thickness" in MODULES
    imported = {target for target, _, _ in imports_of("cartpipe.apps.cli")}
    assert "cartpipe.registry" in imported  # an import inside a function counts


@pytest.mark.parametrize(("source", "target", "allowed"), [
    ("cartpipe.geometry.normals", "cartpipe.geometry.areas", True),
    ("cartpipe.geometry.normals", "cartpipe.errors", False),
    ("cartpipe.stats.precision_stats", "cartpipe.geometry.rigid_fit", True),
    ("cartpipe.registry", "cartpipe.kernels", False),
    ("cartpipe.batch", "cartpipe.apps.cli", False),
    ("cartpipe.kernels.thickness", "cartpipe.kernels._support", True),
    ("cartpipe.kernels.thickness", "cartpipe.kernels.area", False),
    ("cartpipe.kernels.thickness", "cartpipe.apps.synth", False),
    ("cartpipe.apps.precision", "cartpipe.kernels.area", True),
    ("cartpipe.__main__", "cartpipe.apps.cli", True),
    ("cartpipe.kernels.render_map", "cartpipe.kernels.thickness_stats", False),
])
def test_the_rules(source, target, allowed):
    assert (violation(source, target) is None) == allowed


def test_no_module_imports_upwards_and_no_kernel_imports_another():
    found = layer_violations()
    print("\n".join(found))
    assert not found, f"{len(found)} import(s) against the layers:\n" + "\n".join(found)


def heavy_at_top() -> dict:
    """Module -> heavy libraries it imports at the top, for the layers `cartpipe kernels` imports."""
    found = {}
    for module in MODULES:
        if layer(module) == "apps":
            continue  # an app's own imports cost only when that command runs
        heavy = sorted({target.split(".")[0] for target, _, top in imports_of(module)
                        if top and target.split(".")[0] in HEAVY})
        if heavy:
            found[module] = heavy
    return found


def test_heavy_libraries_are_imported_on_use():
    found = heavy_at_top()
    new = {m: libs for m, libs in found.items() if m not in PENDING_LAZY}
    stale = sorted(PENDING_LAZY - set(found))
    print("\n".join(f"{MODULES[m].relative_to(REPO)}: {', '.join(libs)} at module top"
                    for m, libs in sorted(found.items())))
    assert not new, ("import these inside the functions that use them (`cartpipe kernels` imports every kernel "
                     f"module): {new}")
    assert not stale, f"these modules follow the rule now: remove them from PENDING_LAZY: {stale}"


def imported_after(code) -> set:
    """The top-level packages a fresh interpreter has imported after running ``code`` in this checkout."""
    script = f"import sys\n{code}\nprint(__import__('json').dumps(sorted({{m.split('.')[0] for m in sys.modules}})))"
    completed = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, cwd=REPO, check=True)
    return set(json.loads(completed.stdout.splitlines()[-1]))


def test_version_and_the_engine_import_nothing_heavy():
    version = imported_after("import contextlib, io\nfrom cartpipe.apps.cli import main\n"
                             "with contextlib.redirect_stdout(io.StringIO()):\n"
                             "    try:\n        main(['--version'])\n    except SystemExit:\n        pass")
    assert "numpy" not in version and not version & set(HEAVY)
    engine = [m for m in MODULES if layer(m) == "engine" and m != "cartpipe.__main__"]
    loaded = imported_after("\n".join(f"import {m}" for m in engine))
    assert not loaded & set(HEAVY), f"the engine imports {sorted(loaded & set(HEAVY))} at import time"


@pytest.mark.parametrize(("old", "new"), sorted(MOVED_APPS.items()))
def test_a_moved_app_keeps_its_old_name_with_a_warning(old, new):
    import importlib

    sys.modules.pop(old, None)
    with pytest.warns(DeprecationWarning, match=f"{old} moved to {new}"):
        alias = importlib.import_module(old)
    app = importlib.import_module(new)
    public = [name for name in dir(app) if not name.startswith("_") and callable(getattr(app, name))
              and getattr(getattr(app, name), "__module__", "").startswith(new)]
    assert public and all(getattr(alias, name) is getattr(app, name) for name in public)


def test_listing_the_kernels_imports_only_what_pending_modules_still_import():
    """`cartpipe kernels` imports every kernel module: the heavy libraries it loads are those of PENDING_LAZY only.

    Once PENDING_LAZY is empty, listing the kernels imports no heavy library at all.
    """
    found = heavy_at_top()
    pending = sorted({lib for module in PENDING_LAZY for lib in found.get(module, [])})
    # and what those libraries import themselves (trimesh imports PIL)
    allowed = imported_after("\n".join(f"import {lib}" for lib in pending)) & set(HEAVY) if pending else set()
    loaded = imported_after("from cartpipe.registry import default_registry\nlist(default_registry())")
    assert loaded & set(HEAVY) <= allowed, f"imported for the listing: {sorted(loaded & set(HEAVY) - allowed)}"


def test_every_package_folder_is_listed_in_pyproject():
    """A folder left out of ``[tool.setuptools] packages`` is missing from the wheel (a checkout still imports it)."""
    try:
        import tomllib
    except ImportError:  # Python 3.10: tomli, in the test extra there
        import tomli as tomllib
    listed = set(tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    folders = {".".join(path.parent.relative_to(REPO).parts) for path in (REPO / "cartpipe").rglob("__init__.py")}
    folders |= {"cartpipe.kernels", "cartpipe.pipelines"}
    assert listed == folders, f"missing: {sorted(folders - listed)}, stale: {sorted(listed - folders)}"
