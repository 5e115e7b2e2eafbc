"""What a running kernel may ask of the engine: where to write, how to report."""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from pathlib import Path

from cartpipe.errors import UserError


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
    """

    step: str
    pipeline_dir: Path
    staging_dir: Path | None = None
    out_dir: Path | None = None
    quiet: bool = False
    report: dict = field(default_factory=dict)
    warnings: list = field(default_factory=list)
    saved: list = field(default_factory=list)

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
