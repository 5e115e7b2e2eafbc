name: volume
description: >
  Cartilage volume, areas and mean thickness from a scanned cartilage surface and
  the scanned bone under it (Grabner et al. 2007, Sections 3.1-3.7): drop scan
  debris (every substantial part is kept and paired with the bone part under it),
  fill holes, compute exact distances both ways, trim the parts that do not
  correspond (bone overhang, rim tissue standing off the bone by more than d0, tissue
  walls), denoise both trimmed surfaces, stitch each pair into one closed surface and
  measure it; per-part figures are in the step report, the results are the totals.
inputs:
  cartilage: {description: "articular cartilage surface scan (open, normals away from the bone)", glob: "*cart*"}
  bone: {description: "subchondral bone surface scan under it (open, normals towards the cartilage)", glob: "*bone*"}
params:
  units: {default: mm, description: "units of the input files (mm; cm, in or m are scaled to mm)"}
  d0_mm: {default: 2.0, description: "rim tissue standing more than this off the other surface is trimmed (Grabner 3.5: 2 mm)"}
  wall_angle_deg: {default: 45.0, description: "border faces steeper than this to the other surface are tissue wall (90: keep walls)"}
  normal_radius_mm: {default: 1.0, description: "the wall criterion judges normals averaged over this radius (0: each face's own)"}
  d0_everywhere: {default: false, description: "the paper's d0 rule: peel every border thicker than d0_mm (default: only tissue diverging from the other surface)"}
  max_trimmed_percent: {default: 20.0, description: "stop (exit 2) when criteria d0 and wall remove more of either surface than this (100: allow)"}
  denoise_iterations: {default: 3, description: "bilateral denoising passes on each trimmed surface, volume-preserving (Grabner 3.3; 0 = off)"}
  distance_method: {default: exact, description: "exact point-to-triangle distances, or paper (nearest vertex + adjacent faces)"}
steps:
  - load: {path: "${cartilage}", units: "${units}", max_extent_mm: 300}
  - drop_debris
  - fill_holes: {as: {holes_filled: cartilage_holes_filled, hole_area_added: cartilage_hole_area_added, holes_fallback: cartilage_holes_fallback}}
  - load: {path: "${bone}", units: "${units}"}
  - drop_debris
  - fill_holes: {as: {holes_filled: bone_holes_filled, hole_area_added: bone_hole_area_added, holes_fallback: bone_holes_fallback}}
  - pair_parts
  - distance: {method: "${distance_method}"}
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
  - stitch
  - volume
  - mean_thickness
  - save: {path: closed.ply}
results: [volume, cartilage_area, bone_area, mean_thickness, faces_trimmed_extent, faces_trimmed_d0, faces_trimmed_wall,
          cartilage_trimmed_percent, bone_trimmed_percent, cartilage_holes_filled, bone_holes_filled]
