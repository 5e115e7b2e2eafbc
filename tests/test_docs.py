"""The manual: the docs site builds in strict mode, every kernel has its generated reference page,
every method page a docstring links exists, the example kernel works, and the README stays short."""

import html
import importlib.util
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import plyfile
import pytest

REPO = Path(__file__).resolve().parent.parent
METHOD_LINK = re.compile(r"docs/methods/([\w-]+\.md)")

# The README's two set-up commands, exactly as a new user copies them.
SETUP_COMMANDS = [
    "python3 -m venv .venv && . .venv/bin/activate && pip install . && cartpipe run volume data/synthetic/layer-scan",
    'python3 -m venv .venv && . .venv/bin/activate && pip install ".[test]" && python -m pytest -q',
]


# In a fresh process: other tests register kernels of their own in this one's registry.
KERNELS_SCRIPT = """
import json
from cartpipe.registry import default_registry
print(json.dumps([{"name": s.name, "signature": s.signature(), "params": [[p.name, p.type_name] for p in s.params]}
                  for s in default_registry() if s.module.startswith("cartpipe.kernels")]))
"""


def builtin_kernels():
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]))
    completed = subprocess.run([sys.executable, "-c", KERNELS_SCRIPT], capture_output=True, text=True, cwd=REPO,
                               env=env, check=True)
    return json.loads(completed.stdout)


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    """The site as `mkdocs build --strict` makes it, run from another folder (paths must not depend on it)."""
    for module in ("mkdocs", "pymdownx"):
        if importlib.util.find_spec(module) is None:
            pytest.skip(f"{module} is not installed (it is in the docs and test extras)")
    out = tmp_path_factory.mktemp("site")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]))
    completed = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "-f", str(REPO / "mkdocs.yml"),
                                "-d", str(out)], capture_output=True, text=True, cwd=out.parent, env=env, timeout=300)
    assert completed.returncode == 0, completed.stderr
    return out


def test_every_kernel_has_its_generated_reference_page(site):
    specs = builtin_kernels()
    assert len(specs) >= 25
    index = (site / "kernels" / "index.html").read_text()
    for spec in specs:
        name = spec["name"]
        page = site / "kernels" / name / "index.html"
        assert page.is_file(), f"no reference page for kernel {name}"
        text = page.read_text()
        # The declaration block is what `cartpipe kernels NAME` prints: signature and every parameter.
        assert html.escape(f"{name} {spec['signature']}", quote=False) in text, name
        for param, type_name in spec["params"]:
            assert f"  {param} ({type_name}, default" in text, (name, param)
        assert f'href="{name}/"' in index, name


def test_pipeline_excerpts_are_the_files(site):
    """Pipelines are included from pipelines/, never copied: the rendered page holds each file's steps."""
    page = html.unescape(re.sub(r"<[^>]+>", "", (site / "pipelines" / "index.html").read_text()))
    for path in sorted((REPO / "pipelines").glob("*.yaml")):
        for line in path.read_text().splitlines():
            if line.strip().startswith("- "):
                assert line in page, f"{path.name}: {line!r} is not on the Pipelines page"


def test_method_pages_linked_from_the_code_exist():
    """Every docs/methods/<page>.md named in a kernel or engine docstring exists (0 links is fine too)."""
    sources = sorted((REPO / "kernels").glob("*.py")) + sorted((REPO / "cartpipe").rglob("*.py"))
    dangling = [f"{path.relative_to(REPO)}: docs/methods/{name}" for path in sources
                for name in METHOD_LINK.findall(path.read_text()) if not (REPO / "docs" / "methods" / name).is_file()]
    assert not dangling, "links to method pages that do not exist:\n" + "\n".join(dangling)


def test_docstring_method_links_become_site_links():
    spec = importlib.util.spec_from_file_location("docs_hooks", REPO / "docs" / "hooks.py")
    if importlib.util.find_spec("mkdocs") is None:
        pytest.skip("mkdocs is not installed")
    hooks = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(hooks)
    assert hooks.site_links("See docs/methods/trimming.md.") == "See [trimming](../methods/trimming.md)."
    assert hooks.site_links("See ``docs/methods/contact.md#the-rule-fig-9``") == \
        "See [contact](../methods/contact.md#the-rule-fig-9)"
    assert hooks.site_links("[the d0 rule](docs/methods/trimming.md)") == "[the d0 rule](../methods/trimming.md)"


def test_the_example_kernel_of_the_manual_runs(cli):
    bone = REPO / "data" / "synthetic" / "layer-clean" / "bone.ply"
    document = cli("run", REPO / "docs" / "examples" / "vertex-count.yaml", bone,
                   "--kernels", REPO / "docs" / "examples" / "my_kernels", "--json", check_json=True)
    n_vertices = plyfile.PlyData.read(str(bone))["vertex"].count
    assert document["results"]["scaled_vertex_count"] == {"value": 2 * n_vertices, "unit": "count"}


def test_readme_is_short_and_keeps_the_two_setup_commands():
    text = (REPO / "README.md").read_text()
    assert len(text.splitlines()) <= 250
    blocks = re.findall(r"```bash\n(.*?)\n```", text, re.S)
    for command in SETUP_COMMANDS:
        assert command in blocks, f"README set-up command changed or missing: {command}"
    for link in re.findall(r"\]\((docs/[^)#]+)", text):
        assert (REPO / link).exists(), f"README links {link}, which does not exist"
