name: volume
description: >
  Cartilage volume, areas and mean thickness from a scanned cartilage surface and
  the scanned bone under it (Grabner et al. 2007, Sections 3.1-3.7): keep the
  largest component of each scan, fill holes, compute exact distances both ways,
  trim the parts that do not correspond (bone overhang, rim tissue thicker than
  d0), stitch the two surfaces into one closed surface and measure it.
inputs:
  cartilage: {description: "articular cartilage surface scan (open, normals away from the bone)", glob: "*cart*"}
  bone: {description: "subchondral bone surface scan under it (open, normals towards the cartilage)", glob: "*bone*"}
params:
  units: {default: mm, description: "units of the input files (mm, or m to scale to mm)"}
  d0_mm: {default: 2.0, description: "maximum cartilage thickness at the border (Grabner 3.5; 2 mm in the paper)"}
  wall_angle_deg: {default: 45.0, description: "border faces steeper than this to the other surface are tissue wall (90: keep walls)"}
  distance_method: {default: exact, description: "exact point-to-triangle distances, or paper (nearest vertex + adjacent faces)"}
steps:
  - load: {path: "${cartilage}", units: "${units}"}
  - drop_debris
  - fill_holes: {as: {holes_filled: cartilage_holes_filled, hole_area_added: cartilage_hole_area_added, holes_fallback: cartilage_holes_fallback}}
  - load: {path: "${bone}", units: "${units}"}
  - drop_debris
  - fill_holes: {as: {holes_filled: bone_holes_filled, hole_area_added: bone_hole_area_added, holes_fallback: bone_holes_fallback}}
  - pair_parts
  - distance: {method: "${distance_method}"}
  - trim_correspondence: {d0_mm: "${d0_mm}", wall_angle_deg: "${wall_angle_deg}"}
  - stitch
  - volume
  - mean_thickness
  - save: {path: closed.ply}
results: [volume, cartilage_area, bone_area, mean_thickness, faces_trimmed_extent, faces_trimmed_d0, faces_trimmed_wall,
          cartilage_holes_filled, bone_holes_filled]
