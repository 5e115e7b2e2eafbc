"""Synthetic specimens with analytic ground truth (``cartpipe synth``).

A specimen folder holds two independently triangulated scans (binary PLY) and
``truth.json`` with the exact volume, areas, thickness statistics or contact area of the
clean surfaces, computed by converged quadrature of the parametric surfaces, never from a
mesh. See the README section "Synthetic specimens" for the kinds, options and truth fields.

Examples
--------
>>> import tempfile
>>> from cartpipe.apps.synth import SpecimenParams, generate_specimen, load_truth
>>> folder = generate_specimen(SpecimenParams.create("layer", faces=2000, seed=1), tempfile.mkdtemp())
>>> sorted(path.name for path in folder.iterdir())
['bone.ply', 'cartilage.ply', 'truth.json']
>>> truth = load_truth(folder)
>>> round(truth["cartilage_volume"], 2)
1495.37
"""

from cartpipe.apps.synth.command import configure_parser, generate_specimen, params_from_args, run
from cartpipe.apps.synth.specimens import (
    CONTACT_TABLE,
    DEFAULT_EPS1_MM,
    DEFAULT_EPS2_MM,
    KINDS,
    ContactGeometry,
    LayerGeometry,
    ScanOptions,
    ShellGeometry,
    SpecimenParams,
    SpecimenTruth,
    build_model,
    contact_truth,
    load_truth,
)

__all__ = [
    "CONTACT_TABLE",
    "DEFAULT_EPS1_MM",
    "DEFAULT_EPS2_MM",
    "KINDS",
    "ContactGeometry",
    "LayerGeometry",
    "ScanOptions",
    "ShellGeometry",
    "SpecimenParams",
    "SpecimenTruth",
    "build_model",
    "configure_parser",
    "contact_truth",
    "generate_specimen",
    "load_truth",
    "params_from_args",
    "run",
]
