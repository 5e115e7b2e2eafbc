"""Kernel declarations and the registry built from them.

A kernel is a plain function plus one declaration of what it pops, what it pushes
and its typed parameters. Parameter validation, ``cartpipe kernels`` docs and the
static stack check are all derived from that declaration, never written twice.

Examples
--------
>>> from cartpipe import kernel, Input, Output, Param
>>> @kernel(
...     "scaled_area",
...     pops=[Input("mesh", keep=True, description="surface to measure")],
...     pushes=[Output("scaled_area", unit="mm^2", description="area times a factor")],
...     params=[Param("factor", float, 1.0, description="multiplier", min=0)],
...     registry=Registry(),
... )
... def scaled_area(ctx, mesh, *, factor):
...     'Area times a factor.'
...     return mesh.area * factor
"""

from __future__ import annotations

import difflib
import importlib
import importlib.machinery
import importlib.metadata
import importlib.util
import inspect
import math
import pkgutil
import re
import sys
import textwrap
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from cartpipe.errors import PipelineError, UserError
from cartpipe.values import Mesh, Scalar

ENTRY_POINT_GROUP = "cartpipe.kernels"
# Loaded by name, like any plugin package: the engine does not import the kernels.
BUILTIN_KERNELS = "cartpipe.kernels"


class _Required:
    def __repr__(self):
        return "required"


REQUIRED = _Required()

# Whole numbers without a declared maximum (counts, sizes) are bounded by this: a count
# of 1e9 filter passes or hole edges is a typo that would run until killed.
MAX_COUNT = 1_000_000


def _plain_json(value) -> bool:
    """Whether ``value`` is a scalar the result document records exactly (no dates, no NaN)."""
    if isinstance(value, float):
        return math.isfinite(value)
    return value is None or isinstance(value, (str, bool, int))


_TYPE_NAMES = {float: "float", int: "int", bool: "bool", str: "str", "path": "path", list: "list"}


@dataclass(frozen=True)
class Param:
    """One typed kernel parameter.

    Parameters
    ----------
    name : str
        Name used in YAML; lengths end in ``_mm`` (or document mm).
    type : {float, int, bool, str, "path", list}
        Expected type. ``int`` is accepted where ``float`` is expected.
    default : object
        Default value, or ``REQUIRED``.
    description : str
        One line for ``cartpipe kernels NAME``.
    unit : str
        Unit of the value (``mm``, ``deg``, ``count``...), empty when unitless.
    min, max : float, optional
        Inclusive allowed range for numbers.
    exclusive_min : bool
        Whether ``min`` itself is excluded (e.g. a strictly positive length).
    choices : tuple, optional
        Allowed values for strings.
    finite : bool
        Floats must be finite (the default): NaN passes no range check and would switch a
        criterion off silently; set False only where NaN or Inf has a documented meaning.
    writes : bool
        A ``path`` parameter naming an output file under ``--out``: checked by
        ``cartpipe validate`` (relative, no ``..``) and confined to ``--out`` before running.
    suffixes : tuple of str, optional
        The file suffixes a ``path`` parameter may end in (lower case, with the dot), checked
        with the rest: a format the step cannot write is found before the run, not after it.
    """

    name: str
    type: Any
    default: Any = REQUIRED
    description: str = ""
    unit: str = ""
    min: float | None = None
    max: float | None = None
    exclusive_min: bool = False
    choices: tuple | None = None
    finite: bool = True
    writes: bool = False
    suffixes: tuple | None = None

    @property
    def type_name(self) -> str:
        return _TYPE_NAMES.get(self.type, str(self.type))

    @property
    def required(self) -> bool:
        return self.default is REQUIRED

    def check(self, value):
        """Return ``value`` converted to this parameter's type, or raise ``ValueError``."""
        if self.type is float:
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ValueError(f"expects a number, got {value!r}")
            value = float(value)
            if self.finite and not math.isfinite(value):
                raise ValueError(f"must be a finite number, got {value!r}")
        elif self.type is int:
            if isinstance(value, bool) or not isinstance(value, int):
                if isinstance(value, float) and value.is_integer():
                    value = int(value)
                else:
                    raise ValueError(f"expects a whole number, got {value!r}")
        elif self.type is bool:
            if not isinstance(value, bool):
                raise ValueError(f"expects true or false, got {value!r}")
        elif self.type in (str, "path"):
            if not isinstance(value, str) or (self.type == "path" and not value):
                raise ValueError(f"expects a {self.type_name}, got {value!r}")
        elif self.type is list:
            if not isinstance(value, list):
                raise ValueError(f"expects a list, got {value!r}")
            for item in value:
                if not _plain_json(item):
                    raise ValueError(f"list items must be numbers, text or true/false, got {item!r}")
        if self.choices is not None and value not in self.choices:
            raise ValueError(f"must be one of {', '.join(map(str, self.choices))}; got {value!r}")
        if self.min is not None and (value < self.min or (self.exclusive_min and value == self.min)):
            relation = ">" if self.exclusive_min else ">="
            raise ValueError(f"must be {relation} {self.min:g}{' ' + self.unit if self.unit else ''}, got {value!r}")
        if self.max is not None and value > self.max:
            raise ValueError(f"must be <= {self.max:g}{' ' + self.unit if self.unit else ''}, got {value!r}")
        if self.type is int and self.max is None and abs(value) > MAX_COUNT:
            raise ValueError(f"must be at most {MAX_COUNT:g} in size, got {value!r}")
        if self.writes:
            from cartpipe.outdir import check_output_path

            try:
                check_output_path(value)
            except UserError as exc:
                raise ValueError(exc.message + (f" ({exc.hint})" if exc.hint else "")) from None
        if self.suffixes is not None and not value.lower().endswith(self.suffixes):
            raise ValueError(f"must end in {', '.join(self.suffixes)}, got {value!r}")
        return value

    def describe_range(self) -> str:
        if self.choices is not None:
            return "one of " + ", ".join(map(str, self.choices))
        low = "" if self.min is None else f"{'>' if self.exclusive_min else '>='} {self.min:g}"
        high = "" if self.max is None else f"<= {self.max:g}"
        return ", ".join(p for p in (low, high) if p)


@dataclass(frozen=True)
class Input:
    """Something a kernel takes from the stack.

    Parameters
    ----------
    name : str
        For a mesh, a descriptive role (``cartilage``); for a scalar, the name of
        the scalar to take (the topmost scalar with that name).
    kind : {Mesh, Scalar}
    description : str
    requires_fields : tuple of str
        Per-vertex fields the mesh must carry (checked statically, like VTK's typed ports).
    keep : bool
        Read the value but leave it on the stack (measurement kernels such as ``area``).
    """

    name: str
    kind: type = Mesh
    description: str = ""
    requires_fields: tuple = ()
    keep: bool = False


@dataclass(frozen=True)
class Output:
    """Something a kernel pushes.

    Parameters
    ----------
    name : str
        For a scalar, its result name; for a mesh, a descriptive role.
    kind : {Mesh, Scalar}
        Defaults to Scalar when ``unit`` is given, else Mesh.
    unit : str
        Required for scalars.
    like : str, optional
        For a mesh derived from an input: the input's name; the output inherits its
        label and fields (for the static check).
    adds_fields : tuple of str
        Per-vertex fields this output is guaranteed to carry.
    fields_when : dict, optional
        Parameter values under which ``adds_fields`` are added (all must hold), e.g.
        ``{"both": True}``: the static check then knows exactly which mesh carries them.
    ratio : bool
        For a scalar: its zero means none of it (an area, a thickness), so its coefficient of
        variation over specimens means something. False for coordinates and signed changes,
        whose batch summary has no CoV.
    """

    name: str
    kind: type | None = None
    description: str = ""
    unit: str = ""
    like: str | None = None
    adds_fields: tuple = ()
    fields_when: dict = field(default_factory=dict)
    ratio: bool = True

    def fields_added(self, params: dict) -> frozenset:
        """The fields this output gains for these (resolved) parameter values."""
        if all(params.get(name) == value for name, value in self.fields_when.items()):
            return frozenset(self.adds_fields)
        return frozenset()

    def __post_init__(self):
        if self.kind is None:
            object.__setattr__(self, "kind", Scalar if self.unit else Mesh)
        if self.kind is Scalar and not self.unit:
            raise ValueError(f"scalar output {self.name!r} needs a unit ('1' for dimensionless)")


@dataclass
class KernelSpec:
    """A registered kernel: the function and its declaration."""

    name: str
    func: Callable
    pops: list
    pushes: list
    params: list
    doc: str
    module: str
    stack_word: bool = False
    path: str = ""

    def param(self, name):
        for p in self.params:
            if p.name == name:
                return p
        return None

    def signature(self) -> str:
        pops = ", ".join(_port_text(i, keep=i.keep) for i in self.pops) or "-"
        pushes = ", ".join(_port_text(o) for o in self.pushes) or "-"
        return f"( {pops} -- {pushes} )"

    @property
    def summary(self) -> str:
        return self.doc.strip().splitlines()[0] if self.doc.strip() else ""

    def help_text(self) -> str:
        lines = [f"{self.name} {self.signature()}", ""]
        if self.pops:
            lines.append("Pops:")
            for i in self.pops:
                extra = " (kept on the stack)" if i.keep else ""
                fields = f" [needs fields: {', '.join(i.requires_fields)}]" if i.requires_fields else ""
                lines.append(f"  {i.name}: {i.kind.__name__}{extra}{fields}  {i.description}")
        if self.pushes:
            lines.append("Pushes:")
            for o in self.pushes:
                unit = f" [{o.unit}]" if o.unit else ""
                when = "".join(f", with {k}: {str(v).lower() if isinstance(v, bool) else v}"
                               for k, v in o.fields_when.items())
                fields = f" [fields: {', '.join(o.adds_fields)}{when}]" if o.adds_fields else ""
                lines.append(f"  {o.name}: {o.kind.__name__}{unit}{fields}  {o.description}")
        if self.params:
            lines.append("Parameters:")
            for p in self.params:
                default = "required" if p.required else repr(p.default)
                unit = f", unit {p.unit}" if p.unit else ""
                allowed = p.describe_range()
                allowed = f", {allowed}" if allowed else ""
                lines.append(f"  {p.name} ({p.type_name}, default {default}{unit}{allowed})")
                if p.description:
                    lines.append(f"      {p.description}")
        lines += ["", textwrap.dedent(self.doc).strip(), "", f"Defined in: {self.module}"]
        return "\n".join(lines)


def _port_text(port, keep=False):
    kind = "Mesh" if port.kind is Mesh else "Scalar"
    return f"{port.name}:{kind}{'*' if keep else ''}"


# A built-in kernel file declares its kernels as ``@kernel("name", ...)``: the registry reads the
# names from the source and imports a file when one of its kernels is first asked for.
_DECLARED_NAME = re.compile(r"""@kernel\(\s*["']([^"']+)["']""")


class Registry:
    """Kernel name -> :class:`KernelSpec`, with the lookups the CLI and executor need.

    Built-in kernel modules are imported on first use: a run imports the kernels its
    pipeline names, not every kernel file with the libraries behind it. Listing the kernels
    (iterating) imports them all; so does asking for a name no file seems to declare.
    """

    def __init__(self):
        self._kernels: dict[str, KernelSpec] = {}
        self._not_imported: dict[str, str] = {}  # kernel name -> built-in module declaring it, not imported yet
        self.loaded_sources: list[str] = []

    def add(self, spec: KernelSpec):
        declared_by = self._not_imported.get(spec.name)
        if declared_by == spec.module:
            del self._not_imported[spec.name]
        elif declared_by is not None:  # the built-in first, as if every built-in had been imported up front
            self._import(declared_by)
        existing = self._kernels.get(spec.name)
        if existing is not None and existing.module != spec.module:
            if existing.path and existing.path == spec.path:
                return  # the same file imported under a second module name (e.g. a doctest run)
            raise UserError(
                f"kernel {spec.name!r} from {spec.path or spec.module} clashes with the one from "
                f"{existing.path or existing.module}",
                hint="rename one of them",
            )
        self._kernels[spec.name] = spec

    def _import(self, module: str):
        """Import a built-in kernel module found by :meth:`load_builtin` (it registers its kernels)."""
        for name in [name for name, declared_by in self._not_imported.items() if declared_by == module]:
            del self._not_imported[name]
        importlib.import_module(module)  # a built-in kernel that fails to import is a bug

    def _import_all(self):
        for module in sorted(set(self._not_imported.values())):
            self._import(module)

    def _find(self, name):
        if name not in self._kernels and name in self._not_imported:
            self._import(self._not_imported[name])
        if name not in self._kernels:
            self._import_all()  # a kernel declared some other way than the source scan reads
        return self._kernels.get(name)

    def __contains__(self, name):
        return self._find(name) is not None

    def __iter__(self):
        self._import_all()
        return iter(sorted(self._kernels.values(), key=lambda s: s.name))

    def get(self, name: str) -> KernelSpec:
        spec = self._find(name)
        if spec is None:
            raise PipelineError(f"unknown kernel {name!r}{did_you_mean(name, self._kernels)}",
                                hint="`cartpipe kernels` lists them")
        return spec

    # Loading -----------------------------------------------------------------
    # Built-in kernels, entry-point packages and --kernels folders all load the same way:
    # a package whose public modules (not ``_*``, not ``test_*``) are imported, each
    # registering its kernels; ``_*`` modules are the package's helpers, imported by its
    # kernels (``from ._helpers import x``). Built-in modules are imported on first use.
    def load_builtin(self):
        """Register every kernel module of the built-in ``cartpipe.kernels`` package, to import on first use.

        A module whose source declares no kernel as ``@kernel("name", ...)`` (or a
        sub-package) is imported now.
        """
        package = importlib.import_module(BUILTIN_KERNELS)
        for info in pkgutil.iter_modules(package.__path__):
            if info.name.startswith(("_", "test_")):
                continue
            module = f"{package.__name__}.{info.name}"
            # A finder without a folder (a zip import) has no source to scan: import the module now.
            folder = getattr(info.module_finder, "path", None)
            names = [] if info.ispkg or folder is None else _declared_names(Path(folder) / f"{info.name}.py")
            if not names:
                importlib.import_module(module)
            for name in names:
                if name not in self._kernels:
                    self._not_imported[name] = module
        self.loaded_sources.append("builtin")

    @staticmethod
    def _load_package(package, plugin):
        """Import every public module of a kernel package; ``plugin`` names a third-party source for errors."""
        for info in pkgutil.iter_modules(package.__path__):
            if info.name.startswith(("_", "test_")):
                continue
            name = f"{package.__name__}.{info.name}"
            try:
                importlib.import_module(name)
            except UserError:
                raise
            except Exception as exc:  # a broken plugin file: say which, never a traceback
                where = Path(getattr(info.module_finder, "path", name)) / (info.name if info.ispkg else f"{info.name}.py")
                raise UserError(f"{where}: kernel file failed to import: {type(exc).__name__}: {exc}",
                                hint=f"fix it, or leave {plugin} out") from exc

    def load_entry_points(self):
        """Import what installed distributions register under ``cartpipe.kernels``.

        An entry point names a module (its kernels register on import) or a package,
        whose public modules are all imported; cartpipe's own kernels are registered
        this way too (``builtin = "cartpipe.kernels"`` in pyproject.toml).
        """
        for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP):
            if ep.value == BUILTIN_KERNELS:
                if "builtin" not in self.loaded_sources:
                    self.load_builtin()
                continue
            try:
                loaded = ep.load()
                if hasattr(loaded, "__path__"):
                    self._load_package(loaded, plugin=f"the plugin {ep.name!r}")
            except UserError:
                raise
            except Exception as exc:  # a broken plugin must not hide the built-in kernels
                raise UserError(f"kernel plugin {ep.name!r} ({ep.value}) failed to load: {exc}",
                                hint="fix or uninstall that package") from exc
            self.loaded_sources.append(f"entry point {ep.name}")

    def load_directory(self, directory):
        """Import the folder ``directory`` as a package and every public ``*.py`` in it as kernel code.

        The package is ``cartpipe_plugins.<folder name>`` (``my_kernels/`` ->
        ``cartpipe_plugins.my_kernels``; characters other than letters, digits and ``_``
        become ``_``), so its kernels import its helper modules as ``from ._helpers import
        x`` or ``from cartpipe_plugins.my_kernels._helpers import x``. A second folder of
        the same name is refused: one package name for two folders would import the
        wrong helper. Kernels of the same name from two files are refused by ``add``.
        """
        directory = Path(directory)
        if not directory.is_dir():
            raise UserError(f"--kernels {directory}: not a directory")
        directory = directory.resolve()
        if str(directory) in self.loaded_sources:
            return
        package = _folder_package(directory)
        self._load_package(package, plugin=f"--kernels {directory}")
        self.loaded_sources.append(str(directory))


# The namespace of the ``--kernels`` folders' packages: a private one, so that a folder
# named like a module (``kernels`` in a checkout, ``io``) shadows nothing.
PLUGIN_NAMESPACE = "cartpipe_plugins"


def _folder_package(directory: Path):
    """The package module of a ``--kernels`` folder (created, or the one already imported from it)."""
    if PLUGIN_NAMESPACE not in sys.modules:
        namespace = importlib.util.module_from_spec(importlib.machinery.ModuleSpec(PLUGIN_NAMESPACE, None,
                                                                                    is_package=True))
        namespace.__path__ = []  # holds only the folders' packages, set below
        sys.modules[PLUGIN_NAMESPACE] = namespace
    folder_name = re.sub(r"\W", "_", directory.name)
    folder_name = f"_{folder_name}" if folder_name[:1].isdigit() else folder_name
    name = f"{PLUGIN_NAMESPACE}.{folder_name}"
    existing = sys.modules.get(name)
    if existing is not None:
        if [str(directory)] == list(existing.__path__):
            return existing
        raise UserError(f"--kernels {directory}: a folder of the same name was loaded before "
                        f"({existing.__path__[0]}); both would be the package {name}",
                        hint="rename one of the two folders")
    init = directory / "__init__.py"
    if init.is_file():
        spec = importlib.util.spec_from_file_location(name, init, submodule_search_locations=[str(directory)])
    else:
        spec = importlib.machinery.ModuleSpec(name, None, is_package=True)
        spec.submodule_search_locations = [str(directory)]
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    setattr(sys.modules[PLUGIN_NAMESPACE], folder_name, module)
    if spec.loader is not None:
        try:
            spec.loader.exec_module(module)
        except UserError:
            raise
        except Exception as exc:
            del sys.modules[name]
            raise UserError(f"{init}: kernel package failed to import: {type(exc).__name__}: {exc}") from exc
    return module


REGISTRY = Registry()


def _declared_names(path: Path) -> list:
    """The kernel names a kernel file declares as ``@kernel("name", ...)`` (empty when unreadable)."""
    try:
        return _DECLARED_NAME.findall(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError):
        return []


def _source_path(func) -> str:
    try:
        return str(Path(inspect.getsourcefile(func)).resolve())
    except (TypeError, OSError):
        return ""


def did_you_mean(name, candidates) -> str:
    close = difflib.get_close_matches(str(name), list(candidates), n=3, cutoff=0.6)
    return f"; did you mean {' or '.join(repr(c) for c in close)}?" if close else ""


def kernel(name, *, pops=(), pushes=(), params=(), stack_word=False, registry=None):
    """Register the decorated function as a kernel.

    Parameters
    ----------
    name : str
        Name used in pipeline YAML.
    pops : sequence of Input
        In stack order: the last one is the top of the stack.
    pushes : sequence of Output
        In push order: the last one ends on top.
    params : sequence of Param
    stack_word : bool
        For words whose effect cannot be declared as pops and pushes (``pick``): the
        function is called as ``func(stack, **params)`` and moves values itself. It
        runs on the simulated stack of types during the static check and on the real
        stack during the run (:mod:`cartpipe.stack`), so both agree.
    registry : Registry, optional
        Defaults to the process-wide registry.

    Notes
    -----
    Otherwise the function is called as ``func(ctx, *popped, **params)`` and returns its
    pushes in declaration order (a single value when there is one push). Scalar
    pushes may be returned as plain floats: the declaration supplies name and unit.
    """

    def decorate(func):
        doc = inspect.getdoc(func) or ""
        if not doc:
            raise ValueError(f"kernel {name!r} needs a docstring: it is the user documentation")
        names = [p.name for p in params]
        if len(set(names)) != len(names):
            raise ValueError(f"kernel {name!r} declares a parameter twice")
        spec = KernelSpec(
            name=name,
            func=func,
            pops=list(pops),
            pushes=list(pushes),
            params=list(params),
            doc=doc,
            module=getattr(func, "__module__", "?"),
            stack_word=stack_word,
            path=_source_path(func),
        )
        (registry or REGISTRY).add(spec)
        func.kernel_spec = spec
        return func

    return decorate


def default_registry(kernel_dirs=()) -> Registry:
    """The process-wide registry with built-in, entry-point and ``--kernels`` kernels loaded."""
    if not REGISTRY.loaded_sources:
        REGISTRY.load_entry_points()
        if "builtin" not in REGISTRY.loaded_sources:  # not installed: a bare source checkout
            REGISTRY.load_builtin()
    for directory in kernel_dirs:
        REGISTRY.load_directory(directory)
    return REGISTRY
