"""Pipeline files: safe YAML parsing that keeps line numbers, and ``${name}`` substitution."""

from __future__ import annotations

import hashlib
import re
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from cartpipe.errors import PipelineError

MAX_PIPELINE_BYTES = 1_000_000
MAX_NODES = 100_000
MAX_DEPTH = 50
TOP_LEVEL_KEYS = ("name", "description", "inputs", "params", "steps", "results")
STEP_KEYS = ("as",)
_PLACEHOLDER = re.compile(r"\$\{([^}]*)\}")


@dataclass
class InputDecl:
    """A named input file of a pipeline (bound on the command line)."""

    name: str
    description: str = ""
    glob: str | None = None
    line: int | None = None


@dataclass
class ParamDecl:
    """A pipeline-level parameter usable in steps as ``${name}``."""

    name: str
    default: object
    description: str = ""
    line: int | None = None


@dataclass
class Step:
    """One step: a kernel name, its raw (unsubstituted) parameters, and where it is written."""

    index: int
    kernel: str
    params: dict
    param_lines: dict
    rename: object = None
    line: int | None = None

    @property
    def title(self) -> str:
        return f"step {self.index} ({self.kernel})"


@dataclass
class Pipeline:
    name: str
    description: str
    inputs: list
    params: dict
    steps: list
    results: list | None
    path: Path
    sha256: str
    results_line: int | None = None
    warnings: list = field(default_factory=list)

    def input(self, name):
        for decl in self.inputs:
            if decl.name == name:
                return decl
        return None


class _Node:
    """A plain value with the line it was written on."""

    __slots__ = ("value", "line")

    def __init__(self, value, line):
        self.value = value
        self.line = line


def _plain(node: _Node):
    value = node.value
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_plain(v) for v in value]
    return value


class _LineTreeBuilder:
    """Turns a composed YAML node graph into ``_Node`` trees using only safe scalar types.

    Aliases are refused outright: pipelines never need them, and refusing them
    is what defeats "billion laughs" expansion bombs.
    """

    def __init__(self, path):
        self.path = path
        self.count = 0
        self.constructor = yaml.SafeLoader("")

    def build(self, node, depth=0) -> _Node:
        self.count += 1
        line = node.start_mark.line + 1
        if self.count > MAX_NODES:
            raise PipelineError(f"pipeline is too large (more than {MAX_NODES} YAML nodes)", file=self.path, line=line)
        if depth > MAX_DEPTH:
            raise PipelineError(f"pipeline is nested more than {MAX_DEPTH} levels deep", file=self.path, line=line)
        if not node.tag.startswith("tag:yaml.org,2002:") or "python" in node.tag:
            raise PipelineError(f"YAML tag {node.tag!r} is not allowed in a pipeline", file=self.path, line=line)
        if isinstance(node, yaml.MappingNode):
            mapping = {}
            for key_node, value_node in node.value:
                if not isinstance(key_node, yaml.ScalarNode):
                    raise PipelineError("mapping keys must be plain names", file=self.path, line=key_node.start_mark.line + 1)
                key = str(self._scalar(key_node))
                if key in mapping:
                    raise PipelineError(f"key {key!r} appears twice", file=self.path, line=key_node.start_mark.line + 1)
                mapping[key] = self.build(value_node, depth + 1)
            return _Node(mapping, line)
        if isinstance(node, yaml.SequenceNode):
            return _Node([self.build(item, depth + 1) for item in node.value], line)
        return _Node(self._scalar(node), line)

    def _scalar(self, node):
        try:
            return self.constructor.construct_object(node, deep=True)
        except yaml.YAMLError as exc:
            raise PipelineError(f"cannot read value: {exc}", file=self.path, line=node.start_mark.line + 1) from None


def _compose_without_aliases(text, path):
    loader = yaml.SafeLoader(text)
    try:
        # Events first (PyYAML's parser is iterative, its composer recursive): an alias is
        # refused before anything is expanded, and nesting deeper than MAX_DEPTH before the
        # composer could recurse into it (1,000 levels overflow the stack; 100k take minutes).
        depth = 0
        for event in yaml.parse(text, Loader=yaml.SafeLoader):
            if isinstance(event, yaml.AliasEvent):
                raise PipelineError("YAML aliases (*name) are not allowed in a pipeline",
                                    file=path, line=event.start_mark.line + 1)
            if isinstance(event, yaml.CollectionStartEvent):
                depth += 1
                if depth > MAX_DEPTH:
                    raise PipelineError(f"pipeline is nested more than {MAX_DEPTH} levels deep", file=path,
                                        line=event.start_mark.line + 1,
                                        hint="a pipeline needs 4 levels: steps, a step, its params, a list value")
            elif isinstance(event, yaml.CollectionEndEvent):
                depth -= 1
        return loader.get_single_node()
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        raise PipelineError(f"YAML syntax error: {exc.problem}", file=path,
                            line=mark.line + 1 if mark else None) from None
    except yaml.YAMLError as exc:
        raise PipelineError(f"YAML error: {exc}", file=path) from None
    finally:
        loader.dispose()


def load_pipeline(path) -> Pipeline:
    """Read and structurally validate a pipeline file (kernels are checked later).

    Parameters
    ----------
    path : str or Path
        A YAML file, or the name of a built-in pipeline (:func:`cartpipe.catalog.resolve_pipeline`).

    Returns
    -------
    Pipeline

    Raises
    ------
    PipelineError
        With file and line, for anything that is not a well-formed pipeline.
    """
    from cartpipe.catalog import resolve_pipeline

    path = resolve_pipeline(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise PipelineError(f"cannot read pipeline: {exc.strerror}", file=path) from None
    if len(raw) > MAX_PIPELINE_BYTES:
        raise PipelineError(f"pipeline file is larger than {MAX_PIPELINE_BYTES} bytes", file=path)
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise PipelineError("pipeline is not UTF-8 text", file=path) from None
    node = _compose_without_aliases(text, path)
    if node is None:
        raise PipelineError("pipeline file is empty", file=path)
    tree = _LineTreeBuilder(path).build(node)
    if not isinstance(tree.value, dict):
        raise PipelineError("a pipeline is a mapping with name, inputs, params, steps, results",
                            file=path, line=tree.line)
    top = tree.value
    for key, value in top.items():
        if key not in TOP_LEVEL_KEYS:
            from cartpipe.registry import did_you_mean

            raise PipelineError(f"unknown top-level key {key!r}{did_you_mean(key, TOP_LEVEL_KEYS)}",
                                file=path, line=value.line)
    if "steps" not in top:
        raise PipelineError("pipeline has no 'steps'", file=path, line=tree.line)

    pipeline = Pipeline(
        name=str(_plain(top["name"])) if "name" in top else path.stem,
        description=str(_plain(top["description"])) if "description" in top else "",
        inputs=_parse_inputs(top.get("inputs"), path),
        params=_parse_params(top.get("params"), path),
        steps=_parse_steps(top["steps"], path),
        results=None,
        path=path,
        sha256=hashlib.sha256(raw).hexdigest(),
    )
    if "results" in top:
        results = top["results"]
        if not isinstance(results.value, list) or not all(isinstance(r.value, str) for r in results.value):
            raise PipelineError("'results' is a list of scalar names", file=path, line=results.line)
        pipeline.results = [r.value for r in results.value]
        pipeline.results_line = results.line
    clashes = {i.name for i in pipeline.inputs} & set(pipeline.params)
    if clashes:
        raise PipelineError(f"{', '.join(sorted(clashes))} is both an input and a param", file=path)
    return pipeline


def _parse_inputs(node, path):
    if node is None:
        return []
    if not isinstance(node.value, dict):
        raise PipelineError("'inputs' is a mapping of input name to {description, glob}", file=path, line=node.line)
    inputs = []
    for name, spec in node.value.items():
        _check_name(name, path, spec.line)
        if spec.value is None:
            inputs.append(InputDecl(name, line=spec.line))
            continue
        if isinstance(spec.value, str):
            inputs.append(InputDecl(name, description=spec.value, line=spec.line))
            continue
        if not isinstance(spec.value, dict):
            raise PipelineError(f"input {name!r}: expected a description or {{description, glob}}", file=path, line=spec.line)
        unknown = set(spec.value) - {"description", "glob"}
        if unknown:
            raise PipelineError(f"input {name!r}: unknown key {sorted(unknown)[0]!r} (allowed: description, glob)",
                                file=path, line=spec.line)
        plain = _plain(spec)
        glob = plain.get("glob")
        if glob is not None:
            _check_glob(name, glob, path, spec.value["glob"].line)
        inputs.append(InputDecl(name, str(plain.get("description", "")), glob, spec.line))
    return inputs


def _check_glob(name, glob, path, line):
    """An input glob matches file names inside the specimen folder: relative, no '..', text."""
    hint = "write a pattern of file names inside the specimen folder, e.g. glob: \"*cart*.ply\""
    if not isinstance(glob, str) or not glob.strip():
        raise PipelineError(f"input {name!r}: glob must be a non-empty text pattern, got {glob!r}",
                            file=path, line=line, hint=hint)
    if "\x00" in glob:
        raise PipelineError(f"input {name!r}: glob contains a NUL byte", file=path, line=line, hint=hint)
    parts = re.split(r"[\\/]", glob)
    if glob.startswith(("/", "\\", "~")) or re.match(r"^[A-Za-z]:", glob) or ".." in parts:
        raise PipelineError(f"input {name!r}: glob {glob!r} must be relative to the specimen folder "
                            "(no absolute path, '~' or '..')", file=path, line=line, hint=hint)


def _parse_params(node, path):
    if node is None:
        return {}
    if not isinstance(node.value, dict):
        raise PipelineError("'params' is a mapping of name to default (or {default, description})",
                            file=path, line=node.line)
    params = {}
    for name, spec in node.value.items():
        _check_name(name, path, spec.line)
        if isinstance(spec.value, dict):
            unknown = set(spec.value) - {"default", "description"}
            if unknown or "default" not in spec.value:
                raise PipelineError(f"param {name!r}: write either a default value or {{default, description}}",
                                    file=path, line=spec.line)
            plain = _plain(spec)
            params[name] = ParamDecl(name, plain["default"], str(plain.get("description", "")), spec.line)
        else:
            params[name] = ParamDecl(name, _plain(spec), "", spec.line)
    return params


def _parse_steps(node, path):
    if not isinstance(node.value, list) or not node.value:
        raise PipelineError("'steps' is a non-empty list of kernel calls", file=path, line=node.line)
    steps = []
    for index, item in enumerate(node.value, start=1):
        if isinstance(item.value, str):
            steps.append(Step(index, item.value, {}, {}, None, item.line))
            continue
        if not isinstance(item.value, dict):
            raise PipelineError(f"step {index}: write `- kernel_name` or `- kernel_name: {{param: value}}`",
                                file=path, line=item.line)
        kernel_keys = [k for k in item.value if k not in STEP_KEYS]
        if len(kernel_keys) != 1:
            raise PipelineError(f"step {index}: one kernel per step, found {kernel_keys or 'none'}",
                                file=path, line=item.line)
        kernel_name = kernel_keys[0]
        args = item.value[kernel_name]
        if args.value is None:
            args_map = {}
        elif isinstance(args.value, dict):
            args_map = dict(args.value)
        else:
            raise PipelineError(f"step {index} ({kernel_name}): parameters must be a mapping, e.g. {{d0_mm: 2.0}}",
                                file=path, line=args.line)
        rename_node = item.value.get("as") or args_map.pop("as", None)
        params = {k: _plain(v) for k, v in args_map.items()}
        lines = {k: v.line for k, v in args_map.items()}
        rename = _plain(rename_node) if rename_node is not None else None
        if rename is not None and not (isinstance(rename, str) or
                                       (isinstance(rename, dict) and all(isinstance(v, str) for v in rename.values()))):
            raise PipelineError(f"step {index} ({kernel_name}): 'as' is a name or a mapping output -> name",
                                file=path, line=rename_node.line)
        steps.append(Step(index, kernel_name, params, lines, rename, item.line))
    return steps


def _check_name(name, path, line):
    if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", name):
        raise PipelineError(f"{name!r} is not a valid name (letters, digits, underscore)", file=path, line=line)


def substitute(value, variables: dict):
    """Replace ``${name}`` in a parameter value.

    A value that is exactly ``"${name}"`` takes the variable's own type (a number stays
    a number); placeholders inside longer strings are formatted as text.

    Raises
    ------
    KeyError
        With the first unknown name.
    """
    if isinstance(value, list):
        return [substitute(v, variables) for v in value]
    if not isinstance(value, str):
        return value
    whole = _PLACEHOLDER.fullmatch(value.strip())
    if whole:
        name = whole.group(1).strip()
        if name not in variables:
            raise KeyError(name)
        return variables[name]

    def replace(match):
        name = match.group(1).strip()
        if name not in variables:
            raise KeyError(name)
        return str(variables[name])

    return _PLACEHOLDER.sub(replace, value)


def placeholders(value) -> list:
    """Names used as ``${name}`` in a (possibly nested) parameter value."""
    if isinstance(value, list):
        return [n for v in value for n in placeholders(v)]
    if isinstance(value, str):
        return [m.strip() for m in _PLACEHOLDER.findall(value)]
    return []
