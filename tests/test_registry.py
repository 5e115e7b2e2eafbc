"""The registry imports a built-in kernel file when one of its kernels is first asked for.

Each check runs in a fresh interpreter: in this one, other tests have imported kernel files already.
"""

from __future__ import annotations

import json
import subprocess
import sys

from tests.conftest import REPO, SYNTHETIC


def fresh(code: str):
    """The last line ``code`` prints (JSON), run in a fresh interpreter in this checkout."""
    completed = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO, timeout=300)
    assert completed.returncode == 0, completed.stderr
    return json.loads(completed.stdout.splitlines()[-1])


def test_the_names_read_from_the_sources_are_the_kernels_each_file_registers():
    declared, registered = fresh(
        "import json\nfrom cartpipe.registry import default_registry\nregistry = default_registry()\n"
        "declared = dict(registry._not_imported)\n"
        "registered = {spec.name: spec.module for spec in registry}\n"
        "print(json.dumps([declared, registered]))")
    builtin = {name: module for name, module in registered.items() if module.startswith("cartpipe.kernels.")}
    assert len(builtin) >= 25
    assert declared == builtin


def test_a_run_imports_only_the_kernel_files_its_pipeline_names():
    arguments = ["run", "volume", f"cartilage={SYNTHETIC / 'layer-clean' / 'cartilage.ply'}",
                 f"bone={SYNTHETIC / 'layer-clean' / 'bone.ply'}", "--json"]
    code, imported = fresh(
        "import contextlib, io, json, sys\nfrom cartpipe.apps.cli import main\n"
        f"with contextlib.redirect_stdout(io.StringIO()):\n    code = main({arguments!r})\n"
        "print(json.dumps([code, sorted(m for m in sys.modules if m.startswith('cartpipe.kernels.'))]))")
    assert code == 0
    files = {module.rsplit(".", 1)[1] for module in imported}
    assert {"io", "drop_debris", "fill_holes", "pair_parts", "distance", "trim_correspondence", "denoise",
            "stack_words", "stitch", "volume", "mean_thickness"} <= files
    assert not files & {"contact", "thickness", "render_map", "align_targets", "split_solid", "surface_deviation"}


def test_listing_and_unknown_names_see_every_kernel():
    listed, unknown, found = fresh(
        "import json\nfrom cartpipe.errors import PipelineError\nfrom cartpipe.registry import default_registry\n"
        "registry = default_registry()\n"
        "try:\n    registry.get('volum')\n    unknown = ''\nexcept PipelineError as exc:\n    unknown = str(exc)\n"
        "print(json.dumps([len(list(registry)), unknown, 'thickness_stats' in registry]))")
    assert listed >= 25 and found
    assert "unknown kernel 'volum'" in unknown and "volume" in unknown


def test_a_kernel_the_source_scan_misses_is_still_found():
    """A declaration the scan cannot read (say, a name built at import) is found by importing every file."""
    module, listed = fresh(
        "import json\nimport cartpipe.registry as registry_module\n"
        "read = registry_module._declared_names\n"
        "registry_module._declared_names = lambda path: [n for n in read(path) if n != 'save']\n"
        "registry = registry_module.REGISTRY\n"
        "registry.load_builtin()\n"
        "assert 'save' not in registry._not_imported and 'load' in registry._not_imported\n"
        "print(json.dumps([registry.get('save').module, len(list(registry))]))")
    assert module == "cartpipe.kernels.io" and listed >= 25
