"""Binding input files to a pipeline's declared inputs (``cartpipe run``, ``cartpipe batch``, ``cartpipe.run``)."""

from __future__ import annotations

from pathlib import Path

from cartpipe.errors import UserError


def bind_inputs(pipeline, arguments):
    """Map command-line input arguments to the pipeline's declared inputs.

    Parameters
    ----------
    pipeline : Pipeline
    arguments : list of str
        Either paths in declared order, ``name=path`` items, or one specimen folder
        whose files are matched by each input's ``glob`` (default ``*name*``).

    Returns
    -------
    dict
        Input name -> Path.
    """
    names = [decl.name for decl in pipeline.inputs]
    if len(arguments) == 1 and Path(arguments[0]).is_dir():
        return bind_folder(pipeline, Path(arguments[0]))
    bindings, positional = {}, []
    for argument in arguments:
        name, sep, path = argument.partition("=")
        if sep and name in names:
            if name in bindings:
                raise UserError(f"input {name} is given twice")
            bindings[name] = Path(path)
        elif sep and not Path(argument).exists():
            raise UserError(f"{argument}: the pipeline has no input {name!r} (inputs: {', '.join(names) or 'none'})")
        else:
            positional.append(Path(argument))
    free = [n for n in names if n not in bindings]
    if len(positional) > len(free):
        raise UserError(f"{len(positional)} input files given, the pipeline takes {len(names)} "
                        f"({', '.join(names) or 'none'})")
    bindings.update(zip(free, positional))
    return bindings


def bind_folder(pipeline, folder, *, batch=False, globs=None):
    """Bind each input to the one file in ``folder`` matching its glob (none or several is an error).

    ``batch``: the folder is one specimen of a batch, where files cannot be named one by one.
    ``globs``: {input name: glob} used instead of the pipeline's (``cartpipe batch --match``).
    """
    bindings = {}
    globs = globs or {}
    for decl in pipeline.inputs:
        # A pattern written with Windows separators means the same folders everywhere.
        pattern = (globs.get(decl.name) or decl.glob or f"*{decl.name}*").replace("\\", "/")
        # Hidden files and folders (.old/, .DS_Store) are never inputs, at any depth.
        named = sorted(p for p in folder.glob(pattern)
                       if not any(part.startswith(".") for part in p.relative_to(folder).parts))
        matches = [p for p in named if p.is_file()]
        if len(matches) != 1:
            broken = [p.relative_to(folder).as_posix() for p in named if p.is_symlink() and not p.exists()]
            found = ", ".join(p.relative_to(folder).as_posix() for p in matches) or "no file"
            found += f" ({', '.join(broken)}: a broken symlink)" if broken else ""
            hint = ("every specimen folder needs exactly one file matching each input's glob: give the pattern "
                    f"your files follow with --match {decl.name}='PATTERN' (e.g. '*_fc_*'), or rename or link "
                    "the files" if batch else
                    "exactly one file must match; rename files or pass NAME=PATH")
            raise UserError(f"{folder}: input {decl.name} (glob {pattern!r}) matches {found}", hint=hint)
        bindings[decl.name] = matches[0]
    return bindings
