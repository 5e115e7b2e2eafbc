"""``cartpipe precision``: how accurate and how repeatable a scanner and pipeline are.

The method of Ateshian et al. (1991), "Calibration", "Accuracy of measurement" and
"Precision of measurements". Studies:

  accuracy   measured vs calibrated check points, after the least-squares rigid alignment:
             per-direction SD sigma_i and 95 % uncertainty U_i = t sigma_i (eqs. 10, 11);
             repeated sets pooled by RMS (Tables 1 to 3)
  type1      the same points digitised N times: precision index from all N(N-1)/2
             pairwise differences, (n-1)(N-1) degrees of freedom (eqs. 12, 13)
  type2      the same surface scanned N times and realigned through targets: the same
             index from the thickness vectors between every pair of scans, and the
             scanner's per-vertex noise
  thickness  s_t = sqrt(s_b^2 + s_c^2) with Welch-Satterthwaite degrees of freedom
             (eqs. 14, 15, Table 5), from two type2 results or from given indices
  rescans    write N synthetic re-scans of one specimen with targets, to try it all

Each study writes OUT/<study>[-LABEL].json (lengths in mm, with the inputs' SHA-256)
and OUT/<study>[-LABEL].txt, the table it prints (micrometres). The README section "Precision and accuracy" has a
worked example.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np

import cartpipe
from cartpipe.errors import UserError
from cartpipe.meshio import atomic_write, file_sha256, read_mesh

SCHEMA = "cartpipe.precision/1"
SCALE_TO_MM = {"mm": 1.0, "m": 1000.0, "um": 0.001}
XYZ = ("x", "y", "z")
UM_PER_MM = 1000.0
# A pair of scans that overlaps on less than this fraction of the source's vertices is reported.
_LOW_OVERLAP = 0.5


def configure_parser(parser):
    studies = parser.add_subparsers(dest="study", required=True, metavar="STUDY")
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--out", metavar="DIR", help="write <study>[-LABEL].json and .txt here")
    common.add_argument("--label", metavar="NAME",
                        help="name of this run (e.g. bone, vertical); added to the file names")
    common.add_argument("--units", choices=tuple(SCALE_TO_MM), default="mm",
                        help="unit of the input coordinates and values (default mm)")
    common.add_argument("--coverage", type=float, default=0.95, metavar="P",
                        help="two-tailed coverage probability of the uncertainty (default 0.95)")
    common.add_argument("--coverage-factor", type=float, metavar="K",
                        help="use this factor instead of Student's t (Ateshian et al. round t to 2)")

    accuracy = studies.add_parser("accuracy", parents=[common], help="check points against calibrated coordinates",
                                  description=_describe(study_accuracy))
    accuracy.add_argument("--measured", action="append", metavar="CSV",
                          help="measured check points, name,x,y,z or x,y,z (repeat for repeated sets)")
    accuracy.add_argument("--calibrated", action="append", metavar="CSV",
                          help="calibrated coordinates: once for all sets, or once per --measured")
    accuracy.add_argument("--sd", action="append", nargs=3, type=float, metavar=("SX", "SY", "SZ"),
                          help="instead of CSVs: per-direction SDs of one set (repeat per set)")
    accuracy.add_argument("--points", type=int, metavar="N", help="with --sd: check points per set")
    accuracy.add_argument("--sets", type=int, default=1, metavar="K",
                          help="with --sd: each --sd row is already the RMS over K sets (default 1)")
    accuracy.set_defaults(study_handler=study_accuracy)

    type1 = studies.add_parser("type1", parents=[common], help="the same points digitised N times",
                               description=_describe(study_type1))
    type1.add_argument("--sets", nargs="+", required=True, metavar="CSV", help="N >= 2 sets of the same points")
    type1.set_defaults(study_handler=study_type1)

    type2 = studies.add_parser("type2", parents=[common], help="the same surface scanned N times",
                               description=_describe(study_type2))
    type2.add_argument("--scans", nargs="+", required=True, metavar="MESH", help="N >= 2 scans of one surface")
    type2.add_argument("--targets", nargs="+", metavar="CSV",
                       help="alignment targets measured in each scan (one CSV per scan, same order); "
                            "without them the scans must already share a frame")
    type2.add_argument("--method", choices=("ray", "closest"), default="ray",
                       help="thickness vector along the vertex normal (ray, the paper's) or to the closest point")
    type2.add_argument("--max-mm", type=float, default=1.0, metavar="MM",
                       help="deviations beyond this count as non-overlap and are left out (default 1)")
    type2.set_defaults(study_handler=study_type2)

    thickness = studies.add_parser("thickness", parents=[common], help="precision of cartilage thickness",
                                   description=_describe(study_thickness))
    thickness.add_argument("--bone", metavar="JSON", help="type2 result of the bone scans")
    thickness.add_argument("--cartilage", metavar="JSON", help="type2 result of the cartilage scans")
    thickness.add_argument("--bone-index", nargs="+", type=float, metavar="S", help="instead: bone indices (1, 3 or 4)")
    thickness.add_argument("--bone-dof", type=float, metavar="NU", help="their degrees of freedom")
    thickness.add_argument("--cartilage-index", nargs="+", type=float, metavar="S", help="cartilage indices")
    thickness.add_argument("--cartilage-dof", type=float, metavar="NU", help="their degrees of freedom")
    thickness.set_defaults(study_handler=study_thickness)

    rescans = studies.add_parser("rescans", help="write N synthetic re-scans of one specimen",
                                 description=_describe(study_rescans))
    rescans.add_argument("--out", required=True, metavar="DIR", help="folder to write")
    rescans.add_argument("--n", type=int, default=6, metavar="N", help="number of re-scans (default 6)")
    rescans.add_argument("--noise", type=float, default=0.05, metavar="MM",
                         help="vertex noise SD along the normal (default 0.05)")
    rescans.add_argument("--digitising-noise", type=float, default=0.02, metavar="MM",
                         help="target coordinate noise SD (default 0.02)")
    rescans.add_argument("--targets", type=int, default=12, metavar="K", help="alignment targets (default 12)")
    rescans.add_argument("--faces", type=int, default=4000, metavar="N", help="triangles per surface (default 4000)")
    rescans.add_argument("--kind", choices=("layer", "sphere-shell"), default="layer")
    rescans.add_argument("--misplacement-deg", type=float, default=5.0, metavar="DEG",
                         help="largest rotation of a scan (default 5)")
    rescans.add_argument("--misplacement-mm", type=float, default=2.0, metavar="MM",
                         help="largest translation of a scan (default 2)")
    rescans.add_argument("--seed", type=int, default=0, metavar="S")
    rescans.set_defaults(study_handler=study_rescans)


def run(args) -> int:
    # The studies import their estimators (cartpipe.stats.precision_stats) when they run, so
    # that building the CLI parser for every cartpipe command stays fast.
    return args.study_handler(args)



def _describe(handler) -> str:
    return handler.__doc__.strip()


# Studies -------------------------------------------------------------------------------

def study_accuracy(args) -> int:
    """Accuracy against check points (Ateshian et al. 1991, eqs. 10, 11, Tables 1 to 3).

    Every --measured set is aligned onto its calibrated coordinates by the least-squares
    rigid transform; the per-direction SD of the errors is sigma_i (the mean error is
    zero after the alignment) and U_i = t(0.975, n - 1) sigma_i. Several sets are pooled
    by RMS with the sum of their degrees of freedom. With --sd the SDs are given instead
    (e.g. a paper's table): --sd 33 34 45 --points 28 --sets 6 --units um.
    """
    from cartpipe.stats import precision_stats as stats

    scale = SCALE_TO_MM[args.units]
    if args.sd is not None:
        if args.measured or args.calibrated:
            raise UserError("give either --sd values or --measured/--calibrated files, not both")
        if args.points is None or args.points < 3 or args.sets < 1:
            raise UserError("--sd needs --points N (at least 3 check points per set) and --sets >= 1")
        source = f"--sd ({args.sets} set{'s' if args.sets > 1 else ''})"
        sets = [{"source": source, "points": args.points, "sd": np.array(row) * scale,
                 "dof": args.sets * (args.points - 1)} for row in args.sd]
        inputs = []
    else:
        sets, inputs = _check_point_sets(args.measured or [], args.calibrated or [], scale)
    sd, dof = stats.pooled_sd([s["sd"] for s in sets], [s["dof"] for s in sets])
    uncertainty, factor = _uncertainty(sd, dof, args)
    results = {
        "sd": _xyz(sd),
        "uncertainty": _xyz(uncertainty),
        "dof": {"value": dof, "unit": "1"},
        **_factor_entry(factor, args),
    }
    table_sets = [{"source": s["source"], "points": s["points"], "dof": s["dof"], "sd": _xyz(s["sd"]),
                   **({"mean_error": _xyz(s["mean"]), "alignment_rms": _mm(s["alignment_rms"])} if "mean" in s else {})}
                  for s in sets]
    warnings = [f"{s['source']}: check points not in both files are left out: {', '.join(s['unmatched'])}"
                for s in sets if s.get("unmatched")]
    document = _document("accuracy", args, inputs, results, sets=table_sets, warnings=warnings,
                         method="check points aligned onto calibrated coordinates by least-squares rigid fit; "
                                "sigma_i = sample SD of the errors (eq. 10); U_i = k sigma_i (eq. 11); sets pooled "
                                "by RMS, dof = sum of (n - 1)")
    rows = [[str(i + 1), str(s["points"]), _um(s.get("alignment_rms", math.nan)),
             *(_um(v) for v in s.get("mean", [math.nan] * 3)), *(_um(v) for v in s["sd"]), s["source"]]
            for i, s in enumerate(sets)]
    rows.append(["pooled", str(sum(s["points"] for s in sets)), "", "", "", "", *(_um(v) for v in sd), "RMS"])
    rows.append([f"U {_percent(args.coverage)}", "", "", "", "", "", *(_um(v) for v in uncertainty), ""])
    header = ["set", "points", "align_rms", "mean_x", "mean_y", "mean_z", "sd_x", "sd_y", "sd_z", "source"]
    return _finish(document, args, _title(document, "micrometres, axes of the calibrated frame"), header, rows,
                   _factor_text(factor, dof, args))


#: Type I sets whose points lie farther apart than this share of their spread are not one frame's repeats.
TYPE1_APART_SHARE = 0.1


def study_type1(args) -> int:
    """Type I precision: the same points digitised N times (Ateshian et al. 1991, eqs. 12, 13).

    All sets must list the same points (by name, or in the same row order) in one frame.
    For every pair of sets the differences of the n points give a variance per direction;
    s_i^2 = sum over the N(N-1)/2 pairs / (N(N-1)), with (n-1)(N-1) degrees of freedom.
    """
    from cartpipe.stats import precision_stats as stats

    if len(args.sets) < 2:
        raise UserError("type1 needs at least 2 sets (--sets A.csv B.csv ...)")
    scale = SCALE_TO_MM[args.units]
    names, reference = _read_points(args.sets[0], scale)
    points = [reference]
    for path in args.sets[1:]:
        other_names, other = _read_points(path, scale)
        # Paired in the reference's order, whatever order this file lists the points in.
        _, matched, unmatched = _match(names, reference, other_names, other, args.sets[0], path)
        if unmatched:
            raise UserError(f"{path}: lists other points than {args.sets[0]} ({', '.join(unmatched)})",
                            hint="Type I compares the same points in every set")
        points.append(matched)
    if len(reference) < 3:
        raise UserError(f"{args.sets[0]}: {len(reference)} points; a precision index needs at least 3")
    spread = float(np.sqrt(((reference - reference.mean(axis=0)) ** 2).sum(axis=1).mean()))
    for path, other in zip(args.sets[1:], points[1:]):
        # Repeated digitising moves a point by its noise, not by a share of the specimen: sets in two
        # frames (or units) gave a 6-18 mm "index" with exit 0.
        apart = float(np.sqrt(((other - reference) ** 2).sum(axis=1).mean()))
        if apart > TYPE1_APART_SHARE * spread:
            raise UserError(f"{path}: its points lie {apart:.4g} mm (RMS) from those of {args.sets[0]}, "
                            f"{100 * apart / spread:.0f} % of their spread: not the same points digitised in one frame",
                            hint="Type I compares sets in one frame and units; sets in different frames are a "
                                 "Type II study (align them by targets), or check the point order and --units")
    result = stats.pairwise_precision(np.stack(points))
    uncertainty, factor = _uncertainty(result.index, result.dof, args)
    results = {"precision_index": _xyz(result.index), "uncertainty": _xyz(uncertainty),
               "dof": {"value": result.dof, "unit": "1"}, "points": len(reference), "sets": len(points),
               **_factor_entry(factor, args)}
    pairs = [{"sets": [args.sets[i], args.sets[j]], "difference_sd": _xyz(sd)}
             for (i, j), sd in zip(result.pairs, result.pair_sd)]
    inputs = [_input("set", path) for path in args.sets]
    document = _document("type1", args, inputs, results, pairs=pairs,
                         method="pairwise differences of N sets of the same points (eq. 12); "
                                "s_i^2 = sum of pair variances / (N (N - 1)) (eq. 13); dof (n - 1)(N - 1)")
    rows = [[f"{i + 1}-{j + 1}", *(_um(v) for v in sd)] for (i, j), sd in zip(result.pairs, result.pair_sd)]
    rows.append(["index", *(_um(v) for v in result.index)])
    rows.append([f"U {_percent(args.coverage)}", *(_um(v) for v in uncertainty)])
    title = _title(document,
                   f"{len(points)} sets of {len(reference)} points, micrometres (pairs: SD of the differences)")
    return _finish(document, args, title, ["pair", "x", "y", "z"], rows, _factor_text(factor, result.dof, args))


def study_type2(args) -> int:
    """Type II precision: one surface scanned N times (Ateshian et al. 1991, eqs. 12, 13).

    Every scan is moved into the frame of the first through its alignment targets
    (least-squares rigid fit), then for every pair k < l the thickness vector from each
    vertex of scan k to scan l is measured (along the vertex normal, or to the closest
    point); it would be zero for a perfect system. Its components x, y, z and its signed
    length ("normal") give the paper's precision index. The node index is the scanner's
    per-vertex noise along the normal, corrected for the interpolation on scan l (see
    README, "Choices and caveats"). Vertices without overlap (rim, misses, beyond --max-mm) are left out.
    """
    from cartpipe.stats import precision_stats as stats

    n_scans = len(args.scans)
    if n_scans < 2:
        raise UserError("type2 needs at least 2 scans (--scans A.ply B.ply ...)")
    if args.targets is not None and len(args.targets) != n_scans:
        raise UserError(f"{len(args.targets)} target files for {n_scans} scans", hint="give one --targets CSV per scan")
    if not args.max_mm > 0:
        raise UserError("--max-mm must be positive")
    scale = SCALE_TO_MM[args.units]
    scans = [_read_scan(path, scale) for path in args.scans]
    alignments, warnings = _align_scans(scans, args, scale)
    pairs, variances, deviations, weights = _pair_deviations(scans, args, warnings)
    index = stats.precision_index(variances, n_scans)
    node = stats.node_precision(deviations, weights)
    mean_points = float(np.mean([p["points"] for p in pairs]))
    dof = stats.precision_dof(mean_points, n_scans)
    uncertainty, factor = _uncertainty(np.append(index, node.index), dof, args)
    components = XYZ + ("normal",)
    results = {
        "precision_index": _named(index, components),
        "uncertainty": _named(uncertainty[:4], components),
        "node_precision_index": _mm(node.index),
        "node_uncertainty": _mm(uncertainty[4]),
        "dof": {"value": dof, "unit": "1", "points_per_pair": mean_points},
        **_factor_entry(factor, args),
        "node_fit": {"intercept": {"value": node.intercept, "unit": "mm^2"},
                     "slope": {"value": node.slope, "unit": "mm^2"},
                     "mean_corner_weight_square": node.mean_corner_weight_square},
        "scans": n_scans,
    }
    inputs = [_input("scan", path) for path in args.scans] + [_input("targets", p) for p in args.targets or []]
    document = _document("type2", args, inputs, results, pairs=pairs, alignments=alignments, warnings=warnings,
                         method=f"thickness vectors ({args.method}) from every vertex of scan k to scan l, k < l "
                                "(eq. 12, footnote); s_i^2 = sum of pair variances / (N (N - 1)) (eq. 13), dof "
                                "(n - 1)(N - 1) with n the mean number of compared vertices per pair; node index: "
                                "fit of the squared deviations against the corner weights of the tip")
    rows = [[f"{i + 1}-{j + 1}", str(p["points"]), _um(p["mean_deviation"]["value"]),
             *(_um(v) for v in p["deviation_sd"]["value"].values())]
            for (i, j), p in zip(zip(*np.triu_indices(n_scans, 1)), pairs)]
    rows.append(["index", "", "", *(_um(v) for v in index)])
    rows.append([f"U {_percent(args.coverage)}", "", "", *(_um(v) for v in uncertainty[:4])])
    header = ["pair", "points", "mean", "x", "y", "z", "normal"]
    subtitle = (f"{n_scans} scans, {args.method} deviations, micrometres, axes of scan 1 "
                "(pairs: mean and SD of the deviations)")
    notes = (f"node precision index (per-vertex noise along the normal): {_um(node.index)} um, "
             f"U {_percent(args.coverage)} {_um(uncertainty[4])} um\n" + _factor_text(factor, dof, args))
    return _finish(document, args, _title(document, subtitle), header, rows, notes)


def study_thickness(args) -> int:
    """Precision of cartilage thickness (Ateshian et al. 1991, eqs. 14, 15, Table 5).

    s_t = sqrt(s_b^2 + s_c^2) per component from the bone and cartilage Type II indices,
    with the Welch-Satterthwaite degrees of freedom nu_t = s_t^4 / (s_b^4/nu_b + s_c^4/nu_c)
    and U_t = t(0.975, nu_t) s_t. Either --bone/--cartilage type2 result files, or the
    indices themselves: --bone-index 11 6 34 --bone-dof 1930 --cartilage-index 27 23 58
    --cartilage-dof 1910 --units um (1 value: normal; 3: x y z; 4: x y z normal).
    """
    from cartpipe.stats import precision_stats as stats

    explicit = (args.bone_index, args.bone_dof, args.cartilage_index, args.cartilage_dof)
    if args.bone or args.cartilage:
        if any(v is not None for v in explicit) or not (args.bone and args.cartilage):
            raise UserError("give --bone and --cartilage type2 results, or the four --*-index/--*-dof options")
        bone, cartilage = _type2_index(args.bone), _type2_index(args.cartilage)
        inputs = [_input("bone", args.bone), _input("cartilage", args.cartilage)]
        if inputs[0]["sha256"] == inputs[1]["sha256"]:
            # One surface's index twice reads as sqrt(2) times it: not a thickness precision.
            raise UserError(f"--bone {args.bone} and --cartilage {args.cartilage} are the same type2 result",
                            hint="give the type2 result of the bone scans and that of the cartilage scans")
    elif all(v is not None for v in explicit):
        scale = SCALE_TO_MM[args.units]
        bone = _given_index(args.bone_index, args.bone_dof, scale, "--bone-index")
        cartilage = _given_index(args.cartilage_index, args.cartilage_dof, scale, "--cartilage-index")
        inputs = []
    else:
        raise UserError("give --bone and --cartilage type2 results, or --bone-index, --bone-dof, "
                        "--cartilage-index and --cartilage-dof")
    if list(bone) != list(cartilage):
        raise UserError(f"bone components {', '.join(bone)} differ from cartilage components {', '.join(cartilage)}")
    components = tuple(bone)
    result = stats.thickness_precision([bone[c][0] for c in components], [bone[c][1] for c in components],
                                       [cartilage[c][0] for c in components], [cartilage[c][1] for c in components])
    uncertainty, factor = _uncertainty(result.index, result.dof, args)
    factors = np.broadcast_to(factor, result.index.shape).tolist()
    results = {
        "bone_index": _named([bone[c][0] for c in components], components),
        "cartilage_index": _named([cartilage[c][0] for c in components], components),
        "thickness_index": _named(result.index, components),
        "dof": {"value": dict(zip(components, result.dof.tolist())), "unit": "1"},
        "coverage": args.coverage,
        "coverage_factor": {"value": dict(zip(components, factors)), "unit": "1",
                            "source": "given" if args.coverage_factor is not None else "student_t"},
        "uncertainty": _named(uncertainty, components),
    }
    document = _document("thickness", args, inputs, results,
                         method="s_t = sqrt(s_b^2 + s_c^2) (eq. 14); Welch-Satterthwaite dof (eq. 15); U = k s_t")
    rows = [[c, _um(bone[c][0]), f"{bone[c][1]:.0f}", _um(cartilage[c][0]), f"{cartilage[c][1]:.0f}",
             _um(s), f"{nu:.0f}", f"{k:.3f}", _um(u)]
            for c, s, nu, k, u in zip(components, result.index, result.dof, factors, uncertainty)]
    header = ["component", "s_bone", "nu_bone", "s_cartilage", "nu_cartilage", "s_t", "nu_t", "k", "U_t"]
    return _finish(document, args, _title(document, "micrometres"), header, rows,
                   "U_t = k s_t, k = " + ("given" if args.coverage_factor is not None else
                                          f"t({0.5 + args.coverage / 2:g}, nu_t)"))


def study_rescans(args) -> int:
    """Write N synthetic re-scans of one specimen (new triangulation, vertex noise, rigid
    misplacement) with alignment targets digitised with noise, calibrated target
    coordinates and N Type I sets: the folder layout is in cartpipe/precision_synth.py.
    """
    from cartpipe.apps.precision_synth import RescanOptions, make_rescans

    options = RescanOptions(kind=args.kind, scans=args.n, faces=args.faces, noise_mm=args.noise,
                            digitising_noise_mm=args.digitising_noise, targets=args.targets,
                            misplacement_deg=args.misplacement_deg, misplacement_mm=args.misplacement_mm,
                            seed=args.seed)
    manifest = make_rescans(options, args.out)
    print(f"cartpipe precision rescans: {len(manifest['scans'])} scans of a {options.kind} specimen in {args.out} "
          f"(vertex noise {options.noise_mm:g} mm, target noise {options.digitising_noise_mm:g} mm, "
          f"{options.targets} targets)")
    return 0


# Inputs ---------------------------------------------------------------------------------

def _read_points(path, scale):
    from cartpipe.kernels._support import read_targets

    names, points = read_targets(path)
    return names, points * scale


def _match(names, points, reference_names, reference, path, reference_path):
    """Rows of ``points`` paired with ``reference``: by name when both files name them, else by order."""
    from cartpipe.kernels._support import match_targets

    try:
        matched, paired_reference, _, unmatched = match_targets(names, points, reference_names, reference)
    except UserError as exc:
        raise UserError(f"{path} and {reference_path}: {exc.message}", hint=exc.hint) from None
    return matched, paired_reference, unmatched


def _check_point_sets(measured_paths, calibrated_paths, scale):
    from cartpipe.stats import precision_stats as stats

    if not measured_paths:
        raise UserError("accuracy needs --measured CSV files (or --sd values)")
    if len(calibrated_paths) not in (1, len(measured_paths)):
        raise UserError(f"{len(calibrated_paths)} --calibrated files for {len(measured_paths)} --measured files",
                        hint="give one --calibrated file for all sets, or one per --measured file")
    calibrated_paths = calibrated_paths * len(measured_paths) if len(calibrated_paths) == 1 else calibrated_paths
    sets = []
    for measured_path, calibrated_path in zip(measured_paths, calibrated_paths):
        measured_names, measured = _read_points(measured_path, scale)
        calibrated_names, calibrated = _read_points(calibrated_path, scale)
        measured, calibrated, unmatched = _match(measured_names, measured, calibrated_names, calibrated,
                                                 measured_path, calibrated_path)
        if len(measured) < 3:
            raise UserError(f"{measured_path}: {len(measured)} check points matched in {calibrated_path}; "
                            "at least 3 are needed")
        try:
            errors = stats.check_point_errors(measured, calibrated)
        except ValueError as exc:
            raise UserError(f"{measured_path}: cannot align onto {calibrated_path}: {exc}") from None
        sets.append({"source": str(measured_path), "points": len(measured), "sd": errors.sd, "dof": errors.dof,
                     "mean": errors.mean, "alignment_rms": errors.alignment_rms, "unmatched": unmatched})
    inputs = [_input("measured", p) for p in measured_paths]
    inputs += [_input("calibrated", p) for p in dict.fromkeys(calibrated_paths)]
    return sets, inputs


def _read_scan(path, scale):
    vertices, faces = read_mesh(path)
    return vertices * scale, faces


def _align_scans(scans, args, scale):
    """Move scans 2..N into the frame of scan 1 through their targets (in place in ``scans``)."""
    from cartpipe.geometry.rigid_fit import rigid_fit

    if args.targets is None:
        return [], []
    warnings, alignments = [], []
    reference_names, reference = _read_points(args.targets[0], scale)
    for i in range(1, len(scans)):
        names, points = _read_points(args.targets[i], scale)
        moving, fixed, unmatched = _match(names, points, reference_names, reference, args.targets[i], args.targets[0])
        if unmatched:
            warnings.append(f"{args.targets[i]}: targets not in both files are left out: {', '.join(unmatched)}")
        try:
            rotation, translation, rms = rigid_fit(moving, fixed)
        except ValueError as exc:
            raise UserError(f"{args.targets[i]}: cannot align onto {args.targets[0]}: {exc}") from None
        vertices, faces = scans[i]
        scans[i] = (vertices @ rotation.T + translation, faces)
        alignments.append({"scan": args.scans[i], "targets": len(moving), "target_rms_residual": _mm(rms)})
    return alignments, warnings


def _pair_deviations(scans, args, warnings):
    """Deviations from every scan k to every scan l > k, with their per-pair summaries.

    Returns the pair records for the JSON, the (P, 4) variances of the thickness-vector
    components x, y, z and of the signed length, and per pair the signed deviations and
    corner weight squares of the compared vertices. Low overlap is added to ``warnings``.
    """
    from cartpipe.geometry import surface_deviation as deviation

    # Scan 1 is never a target (pairs run i < j).
    targets = [None] + [deviation.deviation_index(*scan, method=args.method) for scan in scans[1:]]
    pairs, variances, deviations, weights = [], [], [], []
    for i, j in zip(*np.triu_indices(len(scans), 1)):
        found = deviation.surface_deviation(*scans[i], *scans[j], method=args.method, max_distance=args.max_mm,
                                        target_index=targets[j])
        valid = found.valid
        if valid.sum() < 3:
            raise UserError(f"{args.scans[i]} and {args.scans[j]}: the scans do not overlap "
                            f"({valid.sum()} of {len(valid)} vertices within {args.max_mm:g} mm)",
                            hint="check the targets and --units, or raise --max-mm")
        if valid.mean() < _LOW_OVERLAP:
            warnings.append(f"{args.scans[i]} -> {args.scans[j]}: only {valid.mean():.0%} of the vertices "
                            "overlap the other scan")
        components = np.column_stack([found.vector[valid], found.distance[valid]])
        variances.append(np.var(components, axis=0, ddof=1))
        deviations.append(found.distance[valid])
        weights.append(found.corner_weight_square[valid])
        pairs.append({"scans": [args.scans[i], args.scans[j]], "points": int(valid.sum()),
                      "excluded_far": found.excluded_far, "excluded_rim": found.excluded_rim,
                      "mean_deviation": _mm(components[:, 3].mean()),
                      "deviation_sd": _named(np.sqrt(variances[-1]), XYZ + ("normal",))})
    return pairs, np.array(variances), deviations, weights


def _type2_index(path):
    try:
        document = json.loads(Path(path).read_text())
    except FileNotFoundError:
        raise UserError(f"{path}: file not found") from None
    except (json.JSONDecodeError, UnicodeDecodeError):
        raise UserError(f"{path}: not a JSON file") from None
    if not isinstance(document, dict) or document.get("schema") != SCHEMA or document.get("study") != "type2":
        raise UserError(f"{path}: not a `cartpipe precision type2` result",
                        hint="run cartpipe precision type2 --out DIR")
    results = document["results"]
    dof = results["dof"]["value"]
    return {name: (value, dof) for name, value in results["precision_index"]["value"].items()}


def _given_index(values, dof, scale, option):
    names = {1: ("normal",), 3: XYZ, 4: XYZ + ("normal",)}.get(len(values))
    if names is None:
        raise UserError(f"{option}: give 1 (normal), 3 (x y z) or 4 (x y z normal) values, not {len(values)}")
    if any(not (np.isfinite(v) and v >= 0) for v in values) or not dof > 0:
        raise UserError(f"{option}: indices must be non-negative and degrees of freedom positive")
    return {name: (value * scale, dof) for name, value in zip(names, values)}


def _input(role, path):
    return {"role": role, "path": str(path), "sha256": file_sha256(path)}


# Outputs --------------------------------------------------------------------------------

def _uncertainty(sd, dof, args):
    from cartpipe.stats import precision_stats as stats

    try:
        return stats.expanded_uncertainty(sd, dof, args.coverage, args.coverage_factor)
    except ValueError as exc:
        raise UserError(f"--coverage: {exc}") from None


def _factor_entry(factor, args):
    return {"coverage": args.coverage,
            "coverage_factor": {"value": factor, "unit": "1",
                                "source": "given" if args.coverage_factor is not None else "student_t"}}


def _factor_text(factor, dof, args):
    if args.coverage_factor is not None:
        return f"U = k s with k = {factor:g} (given); {dof:.0f} degrees of freedom"
    return f"U = t s with t({0.5 + args.coverage / 2:g}, {dof:.0f}) = {factor:.3f}"


def _named(values, names):
    return {"value": {name: float(v) for name, v in zip(names, values)}, "unit": "mm"}


def _xyz(values):
    return _named(values, XYZ)


def _mm(value):
    return {"value": float(value), "unit": "mm"}


def _um(value_mm) -> str:
    """Micrometres with one decimal for the tables; blank for "not applicable" (NaN)."""
    if not np.isfinite(value_mm):
        return ""
    text = f"{value_mm * UM_PER_MM:.1f}"
    return "0.0" if text == "-0.0" else text


def _percent(coverage) -> str:
    return f"{coverage * 100:g} %"


def _document(study, args, inputs, results, method, warnings=(), **sections):
    return {
        "schema": SCHEMA,
        "study": study,
        "label": args.label,
        "cartpipe_version": cartpipe.__version__,
        "reference": "Ateshian et al. 1991, J Biomech 24:761-776",
        "method": method,
        "settings": {"units_in": args.units, "coverage": args.coverage, "coverage_factor": args.coverage_factor,
                     **{k: getattr(args, k) for k in ("method", "max_mm") if hasattr(args, k)}},
        "inputs": inputs,
        "results": results,
        **sections,
        "warnings": list(warnings),
    }


def _title(document, subtitle):
    label = f" ({document['label']})" if document["label"] else ""
    return f"cartpipe precision {document['study']}{label}: {subtitle}"


def _finish(document, args, title, header, rows, notes) -> int:
    widths = [max(len(str(cell)) for cell in column) for column in zip(header, *rows)]
    lines = [title, "  ".join(h.rjust(w) for h, w in zip(header, widths))]
    lines += ["  ".join(str(c).rjust(w) for c, w in zip(row, widths)).rstrip() for row in rows]
    lines += notes.splitlines()
    lines += [f"warning: {w}" for w in document["warnings"]]
    table = "\n".join(lines) + "\n"
    print(table, end="")
    if args.out:
        stem = document["study"] + (f"-{args.label}" if args.label else "")
        out = Path(args.out)
        with atomic_write(out / f"{stem}.json", "w") as stream:
            stream.write(json.dumps(document, indent=2) + "\n")
        with atomic_write(out / f"{stem}.txt", "w") as stream:
            stream.write(table)
        print(f"written: {out / (stem + '.json')}")
    return 0
