"""What a running kernel may ask of the engine: where to write, how to report."""

from __future__ import annotations

import os
import re
import sys
from dataclasses import dataclass, field
from pathlib import Path



@dataclass
class KernelContext:
    """Passed as the first argument of every kernel call.

    Attributes
    ----------
    step : str
        ``"step 3 (stitch)"``, for messages.
    pipeline_dir : Path
        Folder of the pipeline file (relative input paths in YAML resolve against the CWD,
        relative ``save`` paths against the output folder).
    staging_dir : Path or None
        Where ``save`` writes; files move into ``--out`` only when the whole run succeeds.
    out_dir : Path or None
        The user's ``--out`` folder (None: saving is skipped, with a log line).
    report : dict
        Per-step facts a kernel wants in the result document (counts, choices made).
    warnings : list of str
    specimen : str
        What the run's input files are of (:func:`specimen_name`), for figure titles.
    """

    step: str
    pipeline_dir: Path
    staging_dir: Path | None = None
    out_dir: Path | None = None
    quiet: bool = False
    report: dict = field(default_factory=dict)
    warnings: list = field(default_factory=list)
    saved: list = field(default_factory=list)
    specimen: str = ""

    def output_file(self, relative):
        """Where a kernel writes an output file, or None when the run has no ``--out``.

        Paths are relative to ``--out``; absolute paths and ``..`` are refused so a
        pipeline cannot write outside the folder the user chose.
        """
        from cartpipe.outdir import check_output_path

        relative = Path(check_output_path(relative))
        if self.staging_dir is None:
            return None
        target = self.staging_dir / relative
        target.parent.mkdir(parents=True, exist_ok=True)
        self.saved.append(relative)
        return target

    def note(self, **facts):
        """Record facts (numbers, strings, small lists) in this step's report."""
        self.report.update(facts)

    def log(self, message: str):
        if not self.quiet:
            print(f"cartpipe: {self.step}: {message}", file=sys.stderr)

    def warn(self, message: str):
        """A result-affecting caveat: goes to stderr and into the result document."""
        self.warnings.append(message)
        print(f"cartpipe: warning: {self.step}: {message}", file=sys.stderr)


def specimen_name(inputs) -> str:
    """The name of the specimen the input files are of, for titles.

    The common beginning of the file names, cut at a separator
    (``P07-femur-cartilage.stl`` and ``P07-femur-bone.stl`` give ``P07-femur``), a
    single file's name, or, when the names share nothing or only the input's role
    (``cartilage.ply``), the folder that holds the files (a ``batch`` specimen folder).

    Parameters
    ----------
    inputs : dict
        Input name -> path (str or Path), or -> ``{"path": ...}``.

    Examples
    --------
    >>> specimen_name({"cartilage": "k/P07-femur-cartilage.stl", "bone": "k/P07-femur-bone.stl"})
    'P07-femur'
    >>> specimen_name({"cartilage": "s03/cartilage.ply", "bone": "s03/bone.ply"})
    's03'
    """
    paths = [Path(v["path"] if isinstance(v, dict) else v) for v in inputs.values()]
    if not paths:
        return ""
    stems = [p.stem for p in paths]
    common = os.path.commonprefix(stems)
    if common not in stems:
        cut = [m.start() for m in re.finditer(r"[-_. ]", common)]
        common = common[:cut[-1]] if cut else ""
    common = common.strip("-_. ")
    generic = {name.lower() for name in inputs} | {"mesh", "surface"}
    if common and common.lower() not in generic:
        return common
    folders = {p.resolve().parent.name for p in paths}
    return folders.pop() if len(folders) == 1 else "+".join(stems)
