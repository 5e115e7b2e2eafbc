name: denoise-study
description: >
  How much bilateral denoising changes area and volume (Grabner et al. 2007,
  5.2, Table 2): the volume pipeline with its denoise steps' parameters exposed. Both
  scans are cleaned (debris dropped, every substantial part paired with the bone part
  under it, holes filled), trimmed where they do
  not correspond, denoised with `iterations` passes, stitched into one closed
  surface and measured; each denoise step's time is in the result document.
  Run it once per iteration count and compare with iterations=0 (the loop is
  in docs/methods/denoise.md).
inputs:
  cartilage: {description: "articular cartilage surface scan (open, normals away from the bone)", glob: "*cart*"}
  bone: {description: "subchondral bone surface scan under it (open, normals towards the cartilage)", glob: "*bone*"}
params:
  units: {default: mm, description: "units of the input files (mm; cm, in or m are scaled to mm)"}
  iterations: {default: 0, description: "bilateral denoising passes on each surface"}
  sigma_c_mm: {default: 0.0, description: "closeness scale (mm); 0 = each surface's mean edge length"}
  sigma_s_mm: {default: 0.03, description: "similarity scale (mm); Grabner 5.2 uses 0.03"}
  preserve_volume: {default: true, description: "cancel each pass's net swept volume (false: the paper's filter, which shrinks curved surfaces)"}
  d0_mm: {default: 2.0, description: "rim tissue standing more than this off the other surface is trimmed (Grabner 3.5: 2 mm)"}
  wall_angle_deg: {default: 45.0, description: "border faces steeper than this to the other surface are tissue wall (90: keep walls)"}
  normal_radius_mm: {default: 1.0, description: "the wall criterion judges normals averaged over this radius (0: each face's own)"}
  d0_everywhere: {default: false, description: "the paper's d0 rule: peel every border thicker than d0_mm (default: only tissue diverging from the other surface)"}
  max_trimmed_percent: {default: 20.0, description: "stop (exit 2) when criteria d0 and wall remove more of either surface than this (100: allow)"}
steps:
  - load: {path: "${cartilage}", units: "${units}", max_extent_mm: 300}
  - drop_debris
  - fill_holes: {as: {holes_filled: cartilage_holes_filled, hole_area_added: cartilage_hole_area,
                      holes_fallback: cartilage_holes_fallback}}
  - load: {path: "${bone}", units: "${units}"}
  - drop_debris
  - fill_holes: {as: {holes_filled: bone_holes_filled, hole_area_added: bone_hole_area,
                      holes_fallback: bone_holes_fallback}}
  - pair_parts
  - distance
  - trim_correspondence:
      d0_mm: "${d0_mm}"
      wall_angle_deg: "${wall_angle_deg}"
      normal_radius_mm: "${normal_radius_mm}"
      d0_everywhere: "${d0_everywhere}"
      max_trimmed_percent: "${max_trimmed_percent}"
      as: {surface_trimmed_percent: cartilage_trimmed_percent, reference_trimmed_percent: bone_trimmed_percent}
  # Denoise after trimming, so every iteration count stitches the same trimmed surfaces
  # (the trimming rules react to vertex motion at the rim); bone is on top.
  - denoise:
      iterations: "${iterations}"
      sigma_c_mm: "${sigma_c_mm}"
      sigma_s_mm: "${sigma_s_mm}"
      preserve_volume: "${preserve_volume}"
      as: {denoise_area_change: bone_area_change, denoise_swept_volume: bone_swept_volume,
           denoise_volume_change: bone_volume_change}
  - swap
  - denoise:
      iterations: "${iterations}"
      sigma_c_mm: "${sigma_c_mm}"
      sigma_s_mm: "${sigma_s_mm}"
      preserve_volume: "${preserve_volume}"
      as: {denoise_area_change: cartilage_area_change, denoise_swept_volume: cartilage_swept_volume,
           denoise_volume_change: cartilage_volume_change}
  - swap
  - stitch
  - volume
results: [cartilage_area, bone_area, volume, cartilage_area_change, bone_area_change,
          cartilage_swept_volume, bone_swept_volume, cartilage_holes_filled, bone_holes_filled,
          faces_trimmed_extent, faces_trimmed_d0, faces_trimmed_wall, cartilage_trimmed_percent, bone_trimmed_percent]
