"""``cartpipe synth``: write a specimen folder (two PLY scans and ``truth.json``)."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

import cartpipe
from cartpipe.errors import UserError
from cartpipe.meshio import atomic_write
from cartpipe.apps.synth.meshing import scan_mesh, write_ply
from cartpipe.apps.synth.specimens import KINDS, SpecimenParams, build_model

TRUTH_SCHEMA = "cartpipe.synth.truth/1"

# CLI option -> {kind it applies to: geometry field it sets}.
_GEOMETRY_OPTIONS = {
    "thickness_mm": {"layer": "thickness_center_mm", "sphere-shell": "thickness_mm"},
    "overlap_mm": {"contact": "overlap_mm"},
    "offset_mm": {"contact": "offset_mm"},
    "tilt_deg": {"contact": "tilt_deg"},
}
_MAX_FACES = 20_000_000
_MAX_PIECES = 100


def generate_specimen(params: SpecimenParams, out_dir, resolution: int | None = None) -> Path:
    """Generate a specimen folder: both scans as binary PLY plus ``truth.json``.

    Parameters
    ----------
    params : SpecimenParams
    out_dir : str or Path
        Created if missing; existing specimen files in it are replaced atomically.
    resolution : int, optional
        Quadrature resolution (default: the kind's converged default).

    Returns
    -------
    Path
        ``out_dir``.

    Examples
    --------
    >>> import tempfile
    >>> out = Path(tempfile.mkdtemp())
    >>> generate_specimen(SpecimenParams.create("layer", faces=2000, holes=2), out / "layer") == out / "layer"
    True
    """
    model = build_model(params)
    model.validate()
    truth, quadrature = model.truth_sections(resolution)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    # One independent random stream per scan: the two surfaces share no points.
    streams = np.random.SeedSequence(params.scan.seed).spawn(len(model.surface_names))
    meshes = {}
    for scan_surface, stream in zip(model.scan_surfaces(), streams):
        mesh, facts = scan_mesh(scan_surface, params.scan, np.random.default_rng(stream))
        file_name = f"{scan_surface.name}.ply"
        write_ply(mesh, out / file_name)
        meshes[scan_surface.name] = {"file": file_name, **facts}
    document = {
        "schema": TRUTH_SCHEMA,
        "kind": params.kind,
        "cartpipe_version": cartpipe.__version__,
        "params": params.to_dict(),
        "truth": truth,
        "quadrature": quadrature,
        "meshes": meshes,
        "note": "truth describes the clean analytic surfaces; the meshes carry the scan artifacts in params.scan",
    }
    with atomic_write(out / "truth.json", "w") as stream:
        stream.write(json.dumps(document, indent=2) + "\n")
    return out


def configure_parser(parser: argparse.ArgumentParser) -> None:
    """Add the ``cartpipe synth`` arguments to ``parser``.

    Parameters
    ----------
    parser : argparse.ArgumentParser
        Typically the ``synth`` sub-parser of the engine's CLI.
    """
    parser.description = "Write a synthetic specimen (two scans + truth.json with analytic ground truth)."
    parser.add_argument("kind", metavar="KIND", choices=KINDS, help="specimen kind: " + ", ".join(KINDS))
    parser.add_argument("--out", required=True, metavar="DIR", help="specimen folder to write")
    parser.add_argument(
        "--faces", type=int, default=20000, metavar="N", help="approximate triangles per surface (default 20000)"
    )
    parser.add_argument("--seed", type=int, default=0, metavar="S", help="random seed (default 0)")
    artifacts = parser.add_argument_group("scan artifacts (all off by default)")
    artifacts.add_argument(
        "--noise", type=float, default=0.0, metavar="MM", help="Gaussian vertex noise along the normal, SD in mm"
    )
    artifacts.add_argument("--holes", type=int, default=0, metavar="K", help="holes per surface, away from the rim")
    artifacts.add_argument("--fragments", type=int, default=0, metavar="K", help="loose debris pieces per surface")
    artifacts.add_argument(
        "--overhang",
        type=float,
        default=0.0,
        metavar="MM",
        help="bone scan extends MM past the cartilage rim (layer kinds)",
    )
    artifacts.add_argument(
        "--tissue",
        type=float,
        default=0.0,
        metavar="MM",
        help="other tissue lifts the cartilage rim by up to MM (layer kinds)",
    )
    geometry = parser.add_argument_group("geometry (defaults: see README, 'Synthetic specimens')")
    geometry.add_argument(
        "--thickness-mm", type=float, metavar="MM", help="layer: centre thickness; sphere-shell: thickness"
    )
    geometry.add_argument("--overlap-mm", type=float, metavar="MM", help="contact: maximum overlap depth of A into B")
    geometry.add_argument("--offset-mm", type=float, metavar="MM", help="contact: lateral offset of B's sphere centre")
    geometry.add_argument("--tilt-deg", type=float, metavar="DEG", help="contact: tilt of B's cap about B's centre")


def params_from_args(args: argparse.Namespace) -> SpecimenParams:
    """Validate parsed ``cartpipe synth`` arguments and turn them into :class:`SpecimenParams`.

    Raises
    ------
    UserError
        For out-of-range values or options that do not apply to the kind.
    """
    if not 100 <= args.faces <= _MAX_FACES:
        raise UserError(f"--faces must lie in [100, {_MAX_FACES}], not {args.faces}")
    if args.seed < 0:
        raise UserError("--seed must not be negative")
    for name in ("holes", "fragments"):
        if not 0 <= getattr(args, name) <= _MAX_PIECES:
            raise UserError(f"--{name} must lie in [0, {_MAX_PIECES}]")
    for name in ("noise", "overhang", "tissue"):
        value = getattr(args, name)
        if not np.isfinite(value) or value < 0:
            raise UserError(f"--{name} must be a non-negative number of mm")
    options = dict(
        faces=args.faces,
        seed=args.seed,
        noise_mm=args.noise,
        holes=args.holes,
        fragments=args.fragments,
        overhang_mm=args.overhang,
        tissue_mm=args.tissue,
    )
    for option, fields in _GEOMETRY_OPTIONS.items():
        value = getattr(args, option)
        if value is None:
            continue
        flag = "--" + option.replace("_", "-")
        if args.kind not in fields:
            raise UserError(f"{flag} does not apply to {args.kind} specimens")
        if not np.isfinite(value):
            raise UserError(f"{flag} must be a finite number")
        options[fields[args.kind]] = value
    return SpecimenParams.create(args.kind, **options)


def run(args: argparse.Namespace) -> int:
    """Run ``cartpipe synth`` with parsed arguments.

    Prints a short summary to stderr and the specimen folder to stdout.

    Returns
    -------
    int
        Exit code (0).

    Raises
    ------
    UserError
        For invalid options.
    """
    params = params_from_args(args)
    started = time.perf_counter()
    out = generate_specimen(params, args.out)
    document = json.loads((out / "truth.json").read_text())
    scans = ", ".join(f"{m['file']} {m['faces']} faces" for m in document["meshes"].values())
    headline = (
        ("contact_area", "contact_fraction") if params.kind == "contact" else ("cartilage_volume", "mean_thickness_2v")
    )
    facts = ", ".join(f"{k} {document['truth'][k]['value']:.6g} {document['truth'][k]['unit']}" for k in headline)
    print(f"cartpipe synth: {params.kind}: {scans}; {facts} ({time.perf_counter() - started:.1f} s)", file=sys.stderr)
    print(out)
    return 0
