name: thickness-multipart
description: >
  Cartilage thickness map (Ateshian et al. 1991) for a joint surface in several parts
  (e.g. the medial and lateral tibial plateau): every substantial part is kept, scan
  debris dropped. Fill holes of each scan, trim the parts that do not correspond
  (Grabner 3.5), then at every bone vertex the distance along the bone normal to the
  cartilage surface; Table-6 statistics of the whole map and, in thickness_stats'
  report, of each cartilage part the rays meet; a PNG map, and the bone mesh with its
  thickness field.
inputs:
  cartilage: {description: "articular cartilage surface (open scan, normals away from the bone)", glob: "*cart*"}
  bone: {description: "bone surface under it (open or closed, normals out of the bone)", glob: "*bone*"}
params:
  units: {default: mm, description: "units of the input files (mm; cm, in or m are scaled to mm)"}
  d0_mm: {default: 2.0, description: "maximum cartilage thickness at the border, for trimming"}
  wall_angle_deg: {default: 45.0, description: "border faces steeper than this to the other surface are tissue wall (90: keep walls)"}
  max_mm: {default: 10.0, description: "rays that meet the cartilage only farther than this are misses (warned about over 1 %, refused over half)"}
  normals: {default: as_is, description: "an open bone whose normals point away from the cartilage: as_is stops, flip reverses all, auto reverses the components that point away (with a warning); a closed bone is turned outwards by itself"}
  normal_radius_mm: {default: 1.0, description: "ray directions and ends are the surfaces within this radius (0: raw, noisy normals)"}
steps:
  - load: {path: "${cartilage}", units: "${units}", max_extent_mm: 300}
  - drop_debris
  - fill_holes
  - load: {path: "${bone}", units: "${units}"}
  - drop_debris
  - fill_holes: {as: {holes_filled: bone_holes_filled, hole_area_added: bone_hole_area_added, holes_fallback: bone_holes_fallback}}
  - distance
  - trim_correspondence: {d0_mm: "${d0_mm}", wall_angle_deg: "${wall_angle_deg}"}
  - thickness: {max_mm: "${max_mm}", normal_radius_mm: "${normal_radius_mm}", normals: "${normals}"}
  - thickness_stats
  - render_map: {path: thickness_map.png, views: [auto]}
  - save: {path: bone_thickness.ply}
results: [thickness_mean, thickness_sd, thickness_min, thickness_max, thickness_cov,
          thickness_area_weighted_mean, thickness_median, thickness_p95, thickness_miss_fraction, thickness_rays]
