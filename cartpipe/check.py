"""The static check: parameters and stack types of every step, before anything runs."""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from cartpipe.errors import PipelineError, UserError
from cartpipe.pipeline import Pipeline, placeholders, substitute
from cartpipe.registry import Registry, _plain_json, did_you_mean
from cartpipe.stack import MeshType, ScalarType, Stack, StackError, output_names
from cartpipe.values import Mesh

UNBOUND = "<input bound at run time>"


@dataclass
class ResolvedStep:
    """A step with its kernel, final parameter values and output names."""

    step: object
    spec: object
    params: dict
    outputs: list


@dataclass
class CheckResult:
    pipeline: Pipeline
    variables: dict
    steps: list = field(default_factory=list)
    errors: list = field(default_factory=list)
    scalar_sources: dict = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return not self.errors

    def raise_first(self):
        if self.errors:
            raise self.errors[0]


def parse_overrides(pairs) -> dict:
    """``["d0_mm=2.5", "units=m"]`` -> ``{"d0_mm": 2.5, "units": "m"}`` (values read as YAML scalars)."""
    overrides = {}
    for pair in pairs or ():
        name, sep, text = pair.partition("=")
        name = name.strip()
        if not sep or not name:
            raise UserError(f"--set {pair!r}: write NAME=VALUE, e.g. --set d0_mm=2.5")
        try:
            value = yaml.safe_load(text) if text.strip() else ""
        except yaml.YAMLError:
            value = text
        if _YAML11_NUMBER.fullmatch(text.strip()):
            # YAML 1.1 reads 0x10 as 16, 010 as 8, 0b11 as 3 and 1_0 as 10: a typo, not a number meant.
            value = text
        if not isinstance(value, (str, int, float, bool)):  # dicts, lists, null, dates: keep the text
            value = text
        if isinstance(value, str):
            value = _number(value)
        if name in overrides and overrides[name] != value:
            # Which one a run used would be read off the command line's order: say which one is meant.
            raise UserError(f"--set {name} is given twice, as {overrides[name]!r} and {value!r}",
                            hint=f"give --set {name}=... once")
        overrides[name] = value
    return overrides


#: Numbers YAML 1.1 reads in forms nobody types for a measurement: hex, octal, binary, sexagesimal, underscores.
_YAML11_NUMBER = re.compile(r"[+-]?(0[xXoObB][0-9a-fA-F_]+|0[0-7_]+|\d[\d_]*_[\d_.]*|\d+(:[0-5]?\d)+(\.\d*)?)")


def _number(text: str):
    """``1e-3``, ``1e9``, ``nan`` and ``inf`` as numbers (YAML 1.1 reads them as text); other text unchanged."""
    try:
        number = float(text)
    except ValueError:
        return text
    return int(number) if number.is_integer() and re.fullmatch(r"[+-]?\d+(e\+?\d+)?", text.strip(), re.I) else number


def check(pipeline: Pipeline, registry: Registry, overrides=None, bindings=None) -> CheckResult:
    """Check every step of ``pipeline``, collecting all errors rather than stopping at the first.

    Parameters
    ----------
    pipeline : Pipeline
    registry : Registry
    overrides : dict, optional
        ``--set`` values for pipeline params.
    bindings : dict, optional
        Input name -> path. Without it (``cartpipe validate``), input paths are placeholders.

    Returns
    -------
    CheckResult
        ``errors`` holds :class:`PipelineError` instances with file and line.
    """
    path = pipeline.path
    overrides = dict(overrides or {})
    result = CheckResult(pipeline, {})
    unknown = [name for name in overrides if name not in pipeline.params]
    for name in unknown:
        result.errors.append(PipelineError(
            f"--set {name}: the pipeline has no param {name!r}{did_you_mean(name, pipeline.params)}",
            file=path, hint=f"its params are: {', '.join(pipeline.params) or 'none'}"))
    variables = {name: overrides.get(name, decl.default) for name, decl in pipeline.params.items()}
    _check_param_values(pipeline, variables, overrides, result)
    for decl in pipeline.inputs:
        variables[decl.name] = (bindings or {}).get(decl.name, UNBOUND)
    result.variables = variables

    input_names = {decl.name for decl in pipeline.inputs}
    stack = Stack()
    stack_known = True
    for step in pipeline.steps:
        def error(message, line=None, hint=None):
            result.errors.append(PipelineError(message, file=path, line=line or step.line, step=step.title, hint=hint))

        if step.kernel not in registry:
            error(f"unknown kernel {step.kernel!r}{did_you_mean(step.kernel, [s.name for s in registry])}",
                  hint="`cartpipe kernels` lists them")
            stack_known = False
            continue
        spec = registry.get(step.kernel)
        params = _resolve_params(step, spec, variables, error)
        if params is not None:
            _default_label(step, params, input_names)
        try:
            outputs = output_names(spec, step.rename)
        except StackError as exc:
            error(str(exc), hint=exc.hint)
            stack_known = False
            continue
        result.steps.append(ResolvedStep(step, spec, params, outputs))
        if params is None:
            # What a step with a wrong parameter pushes is not known: later steps' stack checks
            # would report its missing outputs as errors of their own.
            stack_known = False
        if not stack_known:
            continue
        try:
            simulate_step(stack, spec, params, outputs, step.index)
        except StackError as exc:
            error(f"stack check: {exc}", hint=exc.hint)
            stack_known = False
    for scalar in stack.scalars:
        result.scalar_sources.setdefault(scalar.name, []).append(scalar.step)
    _check_results(pipeline, result, stack_known)
    return result


def _check_param_values(pipeline, variables, overrides, result):
    """Pipeline params must be values results.json records exactly, with ``${other}`` resolved."""
    for name, decl in pipeline.params.items():
        value = variables[name]
        where = f"--set {name}" if name in overrides else f"param {name}"
        line = None if name in overrides else decl.line
        if isinstance(value, list):
            bad = [v for v in value if not _plain_json(v)]
        else:
            bad = [] if _plain_json(value) else [value]
        if bad and isinstance(decl.default, str) and not isinstance(value, list):
            # A text param given a word YAML reads as a number (`--set kind=nan`): the word.
            variables[name] = str(value)
            continue
        if bad:
            if isinstance(bad[0], float):
                kind, hint = "NaN or Inf", "give a finite number"
            else:
                kind, hint = f"a YAML {type(bad[0]).__name__}", f"quote it to make it text: {name}: \"{bad[0]}\""
            result.errors.append(PipelineError(
                f"{where}: {bad[0]!r} is {kind}, which results.json cannot record", file=pipeline.path, line=line,
                hint=hint))
            variables[name] = str(value)
    # Defaults may refer to other params (``${b}``): resolve them, refusing unknown names and cycles.
    for _ in range(len(pipeline.params) + 1):
        pending = [n for n in pipeline.params if placeholders(variables[n])]
        if not pending:
            return
        for name in pending:
            try:
                variables[name] = substitute(variables[name], variables)
            except KeyError as exc:
                result.errors.append(PipelineError(
                    f"param {name}: ${{{exc.args[0]}}} is not a pipeline param{did_you_mean(exc.args[0], variables)}",
                    file=pipeline.path, line=pipeline.params[name].line,
                    hint=f"params: {', '.join(pipeline.params)}"))
                variables[name] = ""
    for name in pending:
        result.errors.append(PipelineError(
            f"param {name}: its default refers to itself through ${{...}} (a cycle)", file=pipeline.path,
            line=pipeline.params[name].line, hint="give one of the params in the cycle a plain value"))
        variables[name] = ""


def _resolve_params(step, spec, variables, error):
    """Substitute ``${...}`` and type-check every parameter; None when any is wrong."""
    resolved = {}
    ok = True
    for name, raw in step.params.items():
        line = step.param_lines.get(name)
        declared = spec.param(name)
        if declared is None:
            names = [p.name for p in spec.params]
            error(f"{spec.name} has no parameter {name!r}{did_you_mean(name, names)}", line,
                  hint=f"its parameters: {', '.join(names) or 'none'}; see `cartpipe kernels {spec.name}`")
            ok = False
            continue
        unclosed = _unclosed_placeholder(raw)
        if unclosed:
            error(f"parameter {name}: {unclosed!r} opens a ${{...}} it does not close", line,
                  hint="write ${name} with its closing brace")
            ok = False
            continue
        try:
            value = substitute(raw, variables)
        except KeyError as exc:
            known = sorted(variables)
            error(f"parameter {name}: ${{{exc.args[0]}}} is not a pipeline param or input"
                  f"{did_you_mean(exc.args[0], known)}", line,
                  hint=f"declare it under 'params:' (known: {', '.join(known) or 'none'})")
            ok = False
            continue
        if _is_unbound(value):
            resolved[name] = value
            continue
        try:
            resolved[name] = declared.check(value)
        except ValueError as exc:
            error(f"parameter {name} ({declared.type_name}) {exc}", line)
            ok = False
    for declared in spec.params:
        if declared.name not in resolved and declared.name not in step.params:
            if declared.required:
                error(f"{spec.name} needs the parameter {declared.name!r} ({declared.description})")
                ok = False
            else:
                resolved[declared.name] = declared.default
    return resolved if ok else None


def _default_label(step, params, input_names):
    """An empty ``label`` parameter becomes the input name of a bare ``${input}`` path, else the file stem.

    Done here, not in the kernel, so the static check knows the labels ``pick`` will see.
    """
    if params.get("label") != "" or "path" not in step.params:
        return
    raw = str(step.params["path"]).strip()
    if raw.startswith("${") and raw.endswith("}") and raw[2:-1].strip() in input_names:
        params["label"] = raw[2:-1].strip()
    elif isinstance(params.get("path"), str) and not _is_unbound(params["path"]):
        params["label"] = Path(params["path"]).stem


def _is_unbound(value) -> bool:
    """Whether a value still holds an input path that only ``cartpipe run`` knows."""
    if isinstance(value, list):
        return any(_is_unbound(v) for v in value)
    return isinstance(value, str) and UNBOUND in value


def simulate_step(stack: Stack, spec, params, outputs, step_index):
    """Apply one step's effect to a stack of types (raises StackError)."""
    if spec.stack_word:
        spec.func(stack, **params)
        return
    inputs = stack.take(spec)
    by_name = {port.name: value for port, value in zip(spec.pops, inputs)}
    for port, name in zip(spec.pushes, outputs):
        if port.kind is Mesh:
            base = by_name.get(port.like) if port.like else None
            if name != port.name:
                label = name
            elif base is not None:
                label = base.label
            else:
                label = params.get("label") or port.name
            fields = (base.fields if base is not None else frozenset()) | port.fields_added(params)
            stack.push(MeshType(label, fields))
        else:
            stack.push(ScalarType(name, step_index))


def _check_results(pipeline, result, stack_known):
    if pipeline.results is None or not stack_known:
        return
    pushed = {}
    for resolved in result.steps:
        for port, name in zip(resolved.spec.pushes, resolved.outputs):
            if port.kind is not Mesh:
                pushed.setdefault(name, []).append(resolved.step.index)
    for name in pipeline.results:
        if name not in pushed:
            result.errors.append(PipelineError(
                f"result {name!r} is never pushed{did_you_mean(name, pushed)}",
                file=pipeline.path, line=pipeline.results_line,
                hint=f"scalars pushed: {', '.join(sorted(pushed)) or 'none'}"))
        elif len(pushed[name]) > 1:
            steps = " and ".join(str(i) for i in pushed[name])
            result.errors.append(PipelineError(
                f"result {name!r} is pushed by steps {steps}: which one to report is ambiguous",
                file=pipeline.path, line=pipeline.results_line, hint="rename one with `as:`"))


def _unclosed_placeholder(value):
    """The text of a parameter value (or of an item of a list) with a ``${`` and no ``}`` after it, else None."""
    for text in (value if isinstance(value, list) else [value]):
        if isinstance(text, str) and "${" in text and "}" not in text[text.rindex("${"):]:
            return text
    return None
