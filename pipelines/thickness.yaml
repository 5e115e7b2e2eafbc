name: thickness
description: >
  Cartilage thickness map (Ateshian et al. 1991): drop scan debris (every substantial
  part is kept and paired with the bone under it), fill holes, trim the parts that do
  not correspond (Grabner 3.5), denoise, then at every bone vertex under the cartilage
  the distance along the bone normal (at normal_radius_mm) to the cartilage surface;
  Table-6 statistics, a PNG map, and the bone mesh with its thickness field
  (PLY for MeshLab, VTP for ParaView and 3D Slicer).
inputs:
  cartilage: {description: "articular cartilage surface (open scan, normals away from the bone)", glob: "*cart*"}
  bone: {description: "bone surface under it (open or closed, normals out of the bone)", glob: "*bone*"}
params:
  units: {default: mm, description: "units of the input files (mm; cm, in or m are scaled to mm)"}
  d0_mm: {default: 2.0, description: "rim tissue standing more than this off the other surface is trimmed (Grabner 3.5: 2 mm)"}
  wall_angle_deg: {default: 45.0, description: "border faces steeper than this to the other surface are tissue wall (90: keep walls)"}
  normal_radius_mm: {default: 1.0, description: "normals at this scale: the wall criterion's, the rays' directions and ends (0: raw, noisy normals)"}
  d0_everywhere: {default: false, description: "the paper's d0 rule: peel every border thicker than d0_mm (default: only tissue diverging from the other surface)"}
  max_trimmed_percent: {default: 20.0, description: "stop (exit 2) when criteria d0 and wall remove more of either surface than this (100: allow)"}
  denoise_iterations: {default: 0, description: "bilateral denoising passes on each trimmed surface, volume-preserving (Grabner 3.3); off by default: the rays already take both surfaces at normal_radius_mm"}
  max_mm: {default: 10.0, description: "rays that meet the cartilage only farther than this are misses (warned about over 1 %, refused over half)"}
  normals: {default: as_is, description: "an open bone whose normals point away from the cartilage: as_is stops, flip reverses all, auto reverses the components that point away (with a warning); a closed bone is turned outwards by itself"}
steps:
  - load: {path: "${cartilage}", units: "${units}", max_extent_mm: 300}
  - drop_debris
  - fill_holes
  - load: {path: "${bone}", units: "${units}"}
  - drop_debris
  - fill_holes: {as: {holes_filled: bone_holes_filled, hole_area_added: bone_hole_area_added, holes_fallback: bone_holes_fallback}}
  - pair_parts: {one_to_one: false}
  - distance
  - trim_correspondence:
      d0_mm: "${d0_mm}"
      wall_angle_deg: "${wall_angle_deg}"
      normal_radius_mm: "${normal_radius_mm}"
      d0_everywhere: "${d0_everywhere}"
      max_trimmed_percent: "${max_trimmed_percent}"
      as: {surface_trimmed_percent: cartilage_trimmed_percent, reference_trimmed_percent: bone_trimmed_percent}
  # Denoise after trimming (the trimmed surfaces are what is measured, so the filter's
  # volume preservation keeps the volume; the trimming rules judge at their own scale).
  - denoise: {iterations: "${denoise_iterations}", as: {denoise_area_change: bone_denoise_area_change, denoise_volume_change: bone_denoise_volume_change, denoise_swept_volume: bone_denoise_swept_volume}}
  - swap
  - denoise: {iterations: "${denoise_iterations}", as: {denoise_area_change: cartilage_denoise_area_change, denoise_volume_change: cartilage_denoise_volume_change, denoise_swept_volume: cartilage_denoise_swept_volume}}
  - swap
  - thickness: {max_mm: "${max_mm}", normal_radius_mm: "${normal_radius_mm}", normals: "${normals}"}
  - thickness_stats
  - render_map: {path: thickness_map.png, views: [auto]}
  - save: {path: bone_thickness.ply}
  - save: {path: bone_thickness.vtp}
results: [thickness_mean, thickness_sd, thickness_min, thickness_max, thickness_cov,
          thickness_area_weighted_mean, thickness_median, thickness_p95, thickness_miss_fraction, thickness_rays,
          cartilage_trimmed_percent, bone_trimmed_percent]
