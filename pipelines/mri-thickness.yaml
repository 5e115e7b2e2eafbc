name: mri-thickness
description: >
  Cartilage thickness map from a closed cartilage solid (MRI or CT segmentation) and
  the bone it sits on: split the solid into its bone-facing (subchondral) and its
  articular surface (split_solid), then thickness along the normals of the
  bone-facing surface to the articular surface, Table-6 statistics, a PNG map and
  the surface mesh with its thickness field.
inputs:
  cartilage: {description: "closed cartilage solid from a segmentation", glob: "*cart*"}
  bone: {description: "bone surface from the same segmentation", glob: "*bone*"}
params:
  units: {default: mm, description: "units of the input files (mm, or m to scale to mm)"}
  tolerance_mm: {default: 0.1, description: "a solid face within this of the bone counts as bone-facing"}
  max_gap_mm: {default: 0.5, description: "largest gap between solid and bone still counted as bone-facing"}
  max_mm: {default: 10.0, description: "rays that hit farther than this count as misses"}
steps:
  - load: {path: "${cartilage}", units: "${units}", label: solid}
  - largest_component
  - load: {path: "${bone}", units: "${units}"}
  - largest_component
  - split_solid: {tolerance_mm: "${tolerance_mm}", max_gap_mm: "${max_gap_mm}"}
  - thickness: {max_mm: "${max_mm}"}
  - thickness_stats
  - render_map: {path: thickness_map.png, views: [auto]}
  - save: {path: bone_thickness.ply}
results: [thickness_mean, thickness_sd, thickness_min, thickness_max, thickness_cov,
          thickness_area_weighted_mean, thickness_median, thickness_p95, thickness_miss_fraction, thickness_rays]
