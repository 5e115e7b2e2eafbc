"""mkdocs hooks: the kernel reference is generated from the kernel declarations at build time.

Configured in mkdocs.yml (``hooks: [docs/hooks.py]``), so no generated page is committed:

- every built-in kernel gets a page ``kernels/<name>.md`` holding exactly what
  ``cartpipe kernels NAME`` prints (:meth:`cartpipe.registry.KernelSpec.help_text`): the
  declaration as a block, the docstring as text, with its ``docs/methods/<page>.md`` links
  made into links of the site (a link to a missing page fails the strict build);
- ``kernels/index.md`` lists them with their stack signatures and summaries, and the nav
  gets a "Kernel reference" section after "Methods";
- snippet includes (``--8<-- "pipelines/volume.yaml"``) are read from the repository root,
  whatever the working folder, and a missing file fails the build;
- ``<!-- docstring: cartpipe.geometry.normals -->`` on a line of its own is replaced by
  that module's docstring, for methods explained once, in the code.

The checkout next to this file is documented (it is put first on ``sys.path``), not
another installed cartpipe.
"""

from __future__ import annotations

import importlib
import inspect
import re
import sys
import textwrap
from pathlib import Path

from mkdocs.exceptions import PluginError
from mkdocs.structure.files import File

ROOT = Path(__file__).resolve().parent.parent
REFERENCE = "kernels"
_specs: list = []

# docs/methods/<page>.md in a docstring: a Markdown link target, or a plain mention (in backticks or not).
_LINK_TARGET = re.compile(r"\]\(docs/methods/")
_MENTION = re.compile(r"`{0,2}(?<![\w./])docs/methods/([\w-]+\.md(?:#[\w-]+)?)`{0,2}")
_DOCSTRING_MARKER = re.compile(r"^<!-- docstring: ([\w.]+) -->$", re.M)
# A numpy docstring's section heading ("Method" underlined with dashes), as a heading under the page's own.
_NUMPY_SECTION = re.compile(r"^(\S.*)\n-{3,}$", re.M)
# Sphinx roles (:func:`x`, :class:`~x`) read as code.
_SPHINX_ROLE = re.compile(r":(?:func|class|meth|mod|attr|data|obj):`~?")


def builtin_kernels():
    """The registered kernels that cartpipe ships (plugins installed in the environment are left out)."""
    if str(ROOT) not in sys.path:
        sys.path.insert(0, str(ROOT))
    from cartpipe.registry import default_registry

    return sorted((spec for spec in default_registry() if spec.module.startswith("cartpipe.kernels")),
                  key=lambda spec: spec.name)


def on_config(config):
    global _specs
    snippets = config.mdx_configs.setdefault("pymdownx.snippets", {})
    snippets["base_path"] = [str(ROOT)]
    _specs = builtin_kernels()
    reference = [{"All kernels": f"{REFERENCE}/index.md"}]
    reference += [{spec.name: f"{REFERENCE}/{spec.name}.md"} for spec in _specs]
    nav = config.nav
    after = next((i + 1 for i, entry in enumerate(nav) if isinstance(entry, dict) and "Methods" in entry), len(nav))
    nav.insert(after, {"Kernel reference": reference})
    return config


def on_files(files, config):
    files.append(File.generated(config, f"{REFERENCE}/index.md", content=index_page(_specs)))
    for spec in _specs:
        files.append(File.generated(config, f"{REFERENCE}/{spec.name}.md", content=kernel_page(spec)))
    return files


def on_page_markdown(markdown, page, config, files):
    return _DOCSTRING_MARKER.sub(lambda match: module_docstring(match.group(1)), markdown)


def module_docstring(name: str) -> str:
    try:
        module = importlib.import_module(name)
    except ImportError as error:
        raise PluginError(f"docs: <!-- docstring: {name} -->: cannot import {name}: {error}") from error
    doc = inspect.getdoc(module)
    if not doc:
        raise PluginError(f"docs: <!-- docstring: {name} -->: {name} has no docstring")
    return _NUMPY_SECTION.sub(r"### \1", _SPHINX_ROLE.sub("`", doc))


def site_links(text: str) -> str:
    """``docs/methods/x.md`` in a docstring -> a link from a page of kernels/ to that method page."""
    text = _LINK_TARGET.sub("](../methods/", text)
    return _MENTION.sub(lambda m: f"[{m.group(1).split('#')[0][:-3]}](../methods/{m.group(1)})", text)


def kernel_page(spec) -> str:
    help_text = spec.help_text()
    doc = textwrap.dedent(spec.doc).strip()
    # help_text() = declaration, the docstring, "Defined in: module"; the docstring is shown as text.
    cut = help_text.rfind(f"\n\n{doc}\n\n")
    declaration = help_text[:cut] if cut >= 0 else help_text
    body = site_links(_SPHINX_ROLE.sub("`", doc)) if cut >= 0 else ""
    source = Path(spec.path).resolve() if spec.path else None
    where = f"`{spec.module}`"
    if source and source.is_relative_to(ROOT):
        where += f" (`{source.relative_to(ROOT).as_posix()}`)"
    summary, _, rest = body.partition("\n")
    return (f"# `{spec.name}`\n\n{summary}\n\n"
            f"```text\n{declaration}\n```\n\n{rest.strip()}\n\n"
            f"Defined in {where}. The same text: `cartpipe kernels {spec.name}`.\n")


def index_page(specs) -> str:
    lines = ["# Kernel reference", "",
             "Generated from the kernel declarations (`@kernel(...)` in `kernels/*.py`) when the site "
             "is built: each page is what `cartpipe kernels NAME` prints. `NAME*` in a signature is "
             "read and kept on the stack. How the algorithms work is in the method pages.", "",
             "| kernel | stack | what it does |", "|---|---|---|"]
    for spec in specs:
        lines.append(f"| [`{spec.name}`]({spec.name}.md) | `{spec.signature()}` | {spec.summary} |")
    return "\n".join(lines) + "\n"
