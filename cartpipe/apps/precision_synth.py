"""N re-scans of one synthetic specimen, so that a precision study runs without a lab.

Each re-scan is the same analytic specimen (:mod:`cartpipe.apps.synth`) triangulated anew with
fresh vertex noise, then misplaced by a small random rigid motion, as a specimen is when
it is put back into a scanner. Alignment targets fixed to the specimen (around it, at
several heights, like the paper's target rods) are "digitised" in every scan with
isotropic Gaussian noise. The folder written by :func:`make_rescans`::

    rescans.json            what was generated: options, seeds, poses, expected indices
    calibrated.csv          true target coordinates, specimen frame (the "gold standard")
    scan_01/ ... scan_N/    cartilage.ply, bone.ply (misplaced), targets.csv (measured in
                            that scan's frame), pose.json, truth.json (synth's truth of the
                            clean specimen, in the specimen frame)
    type1/set_01.csv ...    scan_01's targets digitised N times (Type I precision)

so that ``cartpipe precision accuracy`` (targets against ``calibrated.csv``), ``type1``
(``type1/*.csv``) and ``type2`` (the scans with their targets) can all be run on it.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

import cartpipe
from cartpipe.errors import UserError
from cartpipe.meshio import atomic_write, read_mesh, write_mesh
from cartpipe.apps.synth import SpecimenParams, generate_specimen
from cartpipe.values import Mesh
from cartpipe.stats.precision_stats import coverage_factor

MANIFEST = "rescans.json"
CALIBRATED = "calibrated.csv"
TARGETS = "targets.csv"
LAYER_KINDS = ("layer", "sphere-shell")
# Targets stand this far (mm) outside the specimen's horizontal outline, and reach this
# far below and above its height range: rods of several lengths around the specimen.
_TARGET_CLEARANCE_MM = (3.0, 10.0)
_TARGET_HEIGHT_MARGIN_MM = (5.0, 15.0)


@dataclass(frozen=True)
class RescanOptions:
    """What :func:`make_rescans` generates.

    Attributes
    ----------
    kind : str
        ``layer`` or ``sphere-shell`` (a cartilage and a bone scan per re-scan).
    scans : int
        N, the number of re-scans (and of Type I target sets).
    faces : int
        Approximate triangles per surface.
    noise_mm : float
        SD of the Gaussian vertex noise along the true normal (the Type II truth).
    digitising_noise_mm : float
        SD of the isotropic Gaussian noise of every measured target coordinate (the
        accuracy and Type I truth).
    targets : int
        Number of alignment targets (12 in Ateshian et al. 1991; the check-point cylinder had 30).
    misplacement_deg, misplacement_mm : float
        Largest rotation angle (random axis) and translation (random direction) of each scan.
    seed : int
        Seed of everything.
    """

    kind: str = "layer"
    scans: int = 6
    faces: int = 4000
    noise_mm: float = 0.05
    digitising_noise_mm: float = 0.02
    targets: int = 12
    misplacement_deg: float = 5.0
    misplacement_mm: float = 2.0
    seed: int = 0

    def validate(self) -> None:
        """Raise :class:`UserError` for options that cannot make a study."""
        if self.kind not in LAYER_KINDS:
            raise UserError(f"re-scans need a layer specimen ({' or '.join(LAYER_KINDS)}), not {self.kind!r}")
        if not 2 <= self.scans <= 100:
            raise UserError(f"--n must lie in [2, 100], not {self.scans}")
        if not 3 <= self.targets <= 10000:
            raise UserError(f"--targets must lie in [3, 10000], not {self.targets}")
        if not 100 <= self.faces <= 5_000_000:
            raise UserError(f"--faces must lie in [100, 5000000], not {self.faces}")
        for name in ("noise_mm", "digitising_noise_mm", "misplacement_deg", "misplacement_mm"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise UserError(f"{name} must be a non-negative number, not {value}")
        if self.misplacement_deg > 90:
            raise UserError("--misplacement-deg must not exceed 90")
        if self.seed < 0:
            raise UserError("--seed must not be negative")


def random_rigid_motion(rng: np.random.Generator, max_deg: float, max_mm: float, centre) -> tuple:
    """A random rotation about ``centre`` (uniform axis, angle in [0, max_deg]) and a translation.

    Returns
    -------
    rotation : (3, 3) ndarray
    translation : (3,) ndarray
        ``moved = x @ rotation.T + translation``.

    Examples
    --------
    >>> R, t = random_rigid_motion(np.random.default_rng(0), 5.0, 2.0, np.zeros(3))
    >>> bool(np.allclose(R @ R.T, np.eye(3))), bool(np.linalg.norm(t) <= 2.0)
    (True, True)
    """
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    angle = np.radians(rng.uniform(0.0, max_deg))
    cross = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    rotation = np.eye(3) + np.sin(angle) * cross + (1.0 - np.cos(angle)) * cross @ cross
    direction = rng.normal(size=3)
    shift = direction / np.linalg.norm(direction) * rng.uniform(0.0, max_mm)
    centre = np.asarray(centre, dtype=np.float64)
    return rotation, centre - rotation @ centre + shift


def place_targets(points, count: int, rng: np.random.Generator) -> np.ndarray:
    """Target positions around a specimen: evenly spread in azimuth, at random heights.

    Parameters
    ----------
    points : (n, 3) ndarray
        The specimen's vertices (its outline sets the ring the targets stand on).
    count : int
    rng : numpy.random.Generator

    Returns
    -------
    (count, 3) ndarray
    """
    low, high = points.min(axis=0), points.max(axis=0)
    centre = 0.5 * (low + high)
    outline = float(np.max(np.linalg.norm(points[:, :2] - centre[:2], axis=1)))
    step = 2.0 * np.pi / count
    azimuth = np.arange(count) * step + rng.uniform(-0.3, 0.3, count) * step
    radius = outline + rng.uniform(*_TARGET_CLEARANCE_MM, count)
    height = rng.uniform(low[2] - _TARGET_HEIGHT_MARGIN_MM[0], high[2] + _TARGET_HEIGHT_MARGIN_MM[1], count)
    return np.column_stack([centre[0] + radius * np.cos(azimuth), centre[1] + radius * np.sin(azimuth), height])


def write_targets(path, names, points) -> None:
    """Write ``name,x,y,z`` rows (mm) with a header, atomically."""
    rows = "".join(f"{name},{x:.6f},{y:.6f},{z:.6f}\n" for name, (x, y, z) in zip(names, points))
    with atomic_write(path, "w") as stream:
        stream.write("name,x,y,z\n" + rows)


def make_rescans(options: RescanOptions, out_dir) -> dict:
    """Write N re-scans of one specimen with their targets (layout: see the module docstring).

    Parameters
    ----------
    options : RescanOptions
    out_dir : str or Path
        Created if missing; files of an earlier run are replaced.

    Returns
    -------
    dict
        The manifest written to ``rescans.json``.

    Examples
    --------
    >>> import tempfile
    >>> manifest = make_rescans(RescanOptions(scans=3, faces=2000), tempfile.mkdtemp())
    >>> manifest["expected"]["node_precision_index"]
    {'value': 0.05, 'unit': 'mm'}
    """
    options.validate()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    scan_streams, placement_stream, digitising_stream = np.random.SeedSequence(options.seed).spawn(3)
    scan_seeds = [int(s) for s in scan_streams.generate_state(options.scans)]
    placement, digitising = np.random.default_rng(placement_stream), np.random.default_rng(digitising_stream)
    names = [f"T{i + 1:02d}" for i in range(options.targets)]
    calibrated = None
    scans = []
    for number, scan_seed in enumerate(scan_seeds, start=1):
        folder = out / f"scan_{number:02d}"
        params = SpecimenParams.create(options.kind, faces=options.faces, seed=scan_seed, noise_mm=options.noise_mm)
        generate_specimen(params, folder)
        meshes = {name: read_mesh(folder / f"{name}.ply") for name in ("cartilage", "bone")}
        if calibrated is None:
            specimen = np.concatenate([vertices for vertices, _ in meshes.values()])
            calibrated = place_targets(specimen, options.targets, placement)
            centre = 0.5 * (specimen.min(axis=0) + specimen.max(axis=0))
        rotation, translation = random_rigid_motion(placement, options.misplacement_deg, options.misplacement_mm,
                                                    centre)
        for name, (vertices, faces) in meshes.items():
            write_mesh(Mesh.from_arrays(vertices @ rotation.T + translation, faces, label=name),
                       folder / f"{name}.ply")
        measured = calibrated @ rotation.T + translation
        write_targets(folder / TARGETS, names, measured + digitising.normal(0.0, options.digitising_noise_mm,
                                                                             measured.shape))
        pose = {"rotation": rotation.tolist(), "translation_mm": translation.tolist(),
                "rotation_deg": float(np.degrees(np.arccos(np.clip((np.trace(rotation) - 1) / 2, -1, 1)))),
                "note": "x_scan = R x_specimen + t; truth.json describes the specimen frame"}
        _write_json(folder / "pose.json", pose)
        scans.append({"folder": folder.name, "seed": scan_seed, **pose})
    write_targets(out / CALIBRATED, names, calibrated)
    first_scan_targets = calibrated @ np.array(scans[0]["rotation"]).T + np.array(scans[0]["translation_mm"])
    type1 = []
    for number in range(1, options.scans + 1):
        path = out / "type1" / f"set_{number:02d}.csv"
        write_targets(path, names, first_scan_targets + digitising.normal(0.0, options.digitising_noise_mm,
                                                                           first_scan_targets.shape))
        type1.append(str(path.relative_to(out)))
    accuracy_dof = options.scans * (options.targets - 1)
    manifest = {
        "schema": "cartpipe.apps.precision.rescans/1",
        "cartpipe_version": cartpipe.__version__,
        "options": dataclasses.asdict(options),
        "scans": scans,
        "calibrated": CALIBRATED,
        "type1_sets": type1,
        "expected": {
            "check_point_sd": {"value": options.digitising_noise_mm, "unit": "mm"},
            "check_point_uncertainty": {"value": coverage_factor(accuracy_dof) * options.digitising_noise_mm,
                                        "unit": "mm", "dof": accuracy_dof},
            "type1_precision_index": {"value": options.digitising_noise_mm, "unit": "mm"},
            "node_precision_index": {"value": options.noise_mm, "unit": "mm"},
        },
        "note": "expected values are the noise SDs the scans were made with; the alignment and the "
                "finite samples move the measured indices by a few per cent",
    }
    _write_json(out / MANIFEST, manifest)
    return manifest


def _write_json(path, document) -> None:
    with atomic_write(path, "w") as stream:
        stream.write(json.dumps(document, indent=2) + "\n")
