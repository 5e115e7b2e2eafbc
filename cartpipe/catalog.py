"""``cartpipe pipelines``: the built-in pipelines, found by name, listed, shown and copied.

The built-in pipelines are package data (``cartpipe.pipelines``, the repository's
``pipelines/`` folder), so ``cartpipe run volume SPECIMEN`` works from any folder of an
installed cartpipe. A pipeline argument is an existing file first (a path always wins),
then a built-in name, with or without ``.yaml``.

Examples
--------
>>> "volume" in builtin_pipelines()
True
>>> resolve_pipeline("volume.yaml") == builtin_pipelines()["volume"]
True
"""

from __future__ import annotations

import re
import shutil
import textwrap
from pathlib import Path

from cartpipe.errors import PipelineError, UserError

SUFFIX = ".yaml"
_SENTENCE_END = re.compile(r"\.\s+(?=[A-Z])")


def builtin_folder() -> Path:
    """The folder holding the built-in pipeline files (installed or in a source checkout)."""
    import cartpipe.pipelines

    return Path(cartpipe.pipelines.__file__).resolve().parent


def builtin_pipelines() -> dict:
    """Built-in pipeline name (the file name without ``.yaml``) -> path, sorted by name."""
    return {path.name[: -len(SUFFIX)]: path for path in sorted(builtin_folder().glob(f"*{SUFFIX}"))}


def resolve_pipeline(spec) -> Path:
    """The pipeline file that a command-line pipeline argument names.

    Parameters
    ----------
    spec : str or Path
        A path to a YAML file, or the name of a built-in pipeline (``volume`` or
        ``volume.yaml``).

    Returns
    -------
    Path

    Raises
    ------
    PipelineError
        Neither an existing file nor a built-in name; the message lists the built-in names.
    """
    path = Path(spec)
    if path.is_file():
        return path
    builtin = builtin_pipelines()
    name = path.name[: -len(SUFFIX)] if path.name.endswith(SUFFIX) else path.name
    is_bare_name = path.name == str(spec)
    if is_bare_name and name in builtin:
        return builtin[name]
    from cartpipe.registry import did_you_mean

    if path.exists():
        raise PipelineError(f"{spec} is not a pipeline file", hint="give a YAML file or a built-in name")
    if name in builtin:  # a path to a file that is not there, named like a built-in one
        raise PipelineError(f"no such pipeline file: {spec}",
                            hint=f"to run the built-in one, write just `{name}`; `cartpipe pipelines` lists them")
    raise PipelineError(f"no pipeline file {spec} and no built-in pipeline {name!r}{did_you_mean(name, builtin)}",
                        hint=f"built-in pipelines: {', '.join(builtin)}; or give the path of a YAML file")


def first_sentence(text: str) -> str:
    """The first sentence of a (folded) description, for one-line listings.

    Examples
    --------
    >>> first_sentence("Cartilage volume (Grabner et al. 2007, 3.1): trim. Then stitch.")
    'Cartilage volume (Grabner et al. 2007, 3.1): trim.'
    """
    flat = " ".join(text.split())
    end = _SENTENCE_END.search(flat)  # a full stop before a capital: "et al. 2007" does not end one
    return flat if end is None else flat[: end.start() + 1]


def param_uses(pipeline, registry) -> dict:
    """Pipeline param name -> the kernel parameters it is passed to as exactly ``${name}``.

    Returns
    -------
    dict of str to list of (Step, Param)
        Only steps whose kernel is registered; the kernel's Param carries the unit,
        type and allowed range that the pipeline param inherits.
    """
    from cartpipe.pipeline import placeholders

    uses = {name: [] for name in pipeline.params}
    for step in pipeline.steps:
        if step.kernel not in registry:
            continue
        spec = registry.get(step.kernel)
        for key, raw in step.params.items():
            declared = spec.param(key)
            if declared is None or not isinstance(raw, str):
                continue
            names = placeholders(raw)
            if len(names) == 1 and raw.strip() == f"${{{names[0]}}}" and names[0] in uses:
                uses[names[0]].append((step, declared))
    return uses


def result_units(pipeline, registry) -> dict:
    """Result name -> unit, from the kernels' declared outputs (empty when a step's kernel is unknown)."""
    from cartpipe.check import check

    units = {}
    for resolved in check(pipeline, registry).steps:
        for port, name in zip(resolved.spec.pushes, resolved.outputs):
            if port.unit:
                units[name] = port.unit
    names = pipeline.results if pipeline.results is not None else list(units)
    return {name: units.get(name, "") for name in names}


def pipeline_help(pipeline, registry) -> str:
    """What ``cartpipe run PIPELINE --help`` prints: description, inputs, params, results.

    A param's unit, type and range come from the kernel parameter it is passed to.
    """
    width = 88
    wrap = lambda text, indent: textwrap.fill(" ".join(str(text).split()), width, initial_indent=indent,
                                              subsequent_indent=indent)
    inputs = " ".join(decl.name.upper() for decl in pipeline.inputs)
    lines = [f"usage: cartpipe run {pipeline.name} {inputs or ''} [--set NAME=VALUE ...] [--out DIR] "
             f"[--json] [--quiet] [--kernels DIR]".replace("  ", " "), "",
             wrap(pipeline.description or pipeline.name, ""), f"(file: {pipeline.path})", ""]
    lines.append("inputs: files in this order, NAME=PATH, or one specimen folder (each input matched by its glob)")
    for decl in pipeline.inputs:
        lines.append(f"  {decl.name}  (glob {decl.glob or '*' + decl.name + '*'})")
        if decl.description:
            lines.append(wrap(decl.description, "      "))
    if not pipeline.inputs:
        lines.append("  (none)")
    lines += ["", "params: --set NAME=VALUE"]
    uses = param_uses(pipeline, registry)
    for name, decl in pipeline.params.items():
        kernel_param = uses[name][0][1] if uses[name] else None
        facts = [f"default {decl.default!r}"]
        if kernel_param is not None:
            facts.insert(0, kernel_param.type_name)
            if kernel_param.unit:
                facts.append(f"unit {kernel_param.unit}")
            if kernel_param.describe_range():
                facts.append(kernel_param.describe_range())
        lines.append(f"  {name}  ({', '.join(facts)})")
        description = decl.description or (kernel_param.description if kernel_param is not None else "")
        if description:
            lines.append(wrap(description, "      "))
        if uses[name]:
            used = ", ".join(f"{step.title} {param.name}" for step, param in uses[name])
            lines.append(wrap(f"used by: {used}", "      "))
    if not pipeline.params:
        lines.append("  (none)")
    units = result_units(pipeline, registry)
    if units:
        lines += ["", "results:"]
        lines.append(wrap(", ".join(f"{name} [{unit}]" if unit else name for name, unit in units.items()), "  "))
    return "\n".join(lines)


# The ``cartpipe pipelines`` command ------------------------------------------------
def configure_parser(parser):
    parser.description = ("List the built-in pipelines, show one, or copy one to start writing your own. "
                          "`cartpipe run NAME ...` runs a built-in pipeline by name.")
    actions = parser.add_subparsers(dest="action", metavar="ACTION")
    show = actions.add_parser("show", help="print a pipeline's YAML (a built-in name or a file)")
    show.add_argument("name", metavar="NAME")
    copy = actions.add_parser("copy", help="copy a built-in pipeline into DIR (or to FILE.yaml), to edit it")
    copy.add_argument("name", metavar="NAME")
    copy.add_argument("dir", metavar="DIR", help="folder to copy it into (created if missing), or a file name "
                                                 "ending in .yaml")
    copy.add_argument("--force", action="store_true", help="overwrite an existing file of that name")


def _builtin(name) -> Path:
    builtin = builtin_pipelines()
    key = name[: -len(SUFFIX)] if name.endswith(SUFFIX) else name
    if key not in builtin:
        from cartpipe.registry import did_you_mean

        raise UserError(f"no built-in pipeline {name!r}{did_you_mean(key, builtin)}",
                        hint=f"built-in pipelines: {', '.join(builtin)}")
    return builtin[key]


def run(args) -> int:
    if args.action == "show":
        # PIPELINE is an existing file first, else a built-in name, as everywhere else.
        print(resolve_pipeline(args.name).read_text(encoding="utf-8"), end="")
        return 0
    if args.action == "copy":
        source = _builtin(args.name)
        folder = Path(args.dir)
        if folder.suffix.lower() in (".yaml", ".yml") and not folder.is_dir():
            folder, target = folder.parent, folder  # a file name: `copy contact mine.yaml` means that file
        else:
            if folder.exists() and not folder.is_dir():
                raise UserError(f"{folder} is not a folder", hint="give the folder to copy the pipeline into")
            target = folder / source.name
        if target.exists() and not args.force:
            raise UserError(f"{target} already exists", hint="pass --force to overwrite it, or choose another DIR")
        folder.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(source, target)
        print(f"{target}  (run it with: cartpipe run {target} ...)")
        return 0
    from cartpipe.pipeline import load_pipeline

    pipelines = {name: load_pipeline(path) for name, path in builtin_pipelines().items()}
    inputs = {name: " ".join(d.name for d in p.inputs) for name, p in pipelines.items()}
    width, input_width = max(map(len, pipelines)), max(map(len, inputs.values()))
    for name, pipeline in pipelines.items():
        # the part of the first sentence before its colon says what the pipeline measures
        summary = first_sentence(pipeline.description).split(": ", 1)[0].rstrip(".")
        print(f"{name:<{width}}  {inputs[name]:<{input_width}}  {summary}")
    print("\n`cartpipe run NAME --help` describes one; `cartpipe pipelines copy NAME DIR` copies it to edit.")
    return 0
