name: mri-thickness
description: >
  Cartilage thickness map from a closed cartilage solid (MRI or CT segmentation) and
  the bone it sits on (Ateshian et al. 1991): from every bone vertex under the
  cartilage footprint, along the bone normal at normal_radius_mm, the length of the
  ray inside the solid; rays leaving through the side wall or starting outside the
  footprint are NaN (the rule: cartpipe.geometry.solid_thickness). Table-6
  statistics, a PNG map and the bone faces under the footprint with the thickness field.
inputs:
  cartilage: {description: "closed cartilage solid from a segmentation", glob: "*cart*"}
  bone: {description: "bone surface from the same segmentation", glob: "*bone*"}
params:
  units: {default: mm, description: "units of the input files (mm; cm, in or m are scaled to mm)"}
  max_gap_mm: {default: 0.5, description: "largest gap between bone and solid still under the cartilage footprint"}
  wall_angle_deg: {default: 60.0, description: "a ray leaving through a face steeper than this to it leaves through the side wall (NaN)"}
  normal_radius_mm: {default: 1.0, description: "bone normals (ray directions) are those of the surface within this radius"}
  max_mm: {default: 10.0, description: "rays that have not left the solid within this count as misses"}
steps:
  - load: {path: "${cartilage}", units: "${units}", label: cartilage, max_extent_mm: 300}
  - drop_debris
  - load: {path: "${bone}", units: "${units}"}
  - drop_debris
  - thickness: {max_mm: "${max_mm}", max_gap_mm: "${max_gap_mm}", wall_angle_deg: "${wall_angle_deg}",
                normal_radius_mm: "${normal_radius_mm}"}
  - thickness_stats
  - render_map: {path: thickness_map.png, views: [auto]}
  - save: {path: bone_thickness.ply}
results: [thickness_mean, thickness_sd, thickness_min, thickness_max, thickness_cov,
          thickness_area_weighted_mean, thickness_median, thickness_p95, thickness_miss_fraction, thickness_rays]
