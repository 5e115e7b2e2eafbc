name: contact
description: >
  Contact area between two opposing cartilage surfaces (Grabner et al. 2007,
  Section 3.8): both relaxed surfaces are moved into their loaded relative pose
  (optional rigid 4x4 matrices), and the area of A that overlaps B by less than
  eps2 or lies within eps1 of it (inside B's border) is the contact area under
  load, measured with sub-triangle accuracy. Saves A with its gap map and a PNG of
  the overlap map (like the paper's Fig. 12). Scan debris is dropped; every
  substantial part is kept (a tibia's two plateaus). Closed solids (MRI/CT
  segmentations) are measured on the side facing the other surface.
inputs:
  surface_a: {description: "cartilage surface A (the one the contact is measured on)", glob: "*surface_a*"}
  surface_b: {description: "opposing cartilage surface B", glob: "*surface_b*"}
params:
  units: {default: mm, description: "units of the input files (mm; cm, in or m are scaled to mm)"}
  transform_a: {default: "", description: "4x4 matrix file [R t; 0 0 0 1] (t in transform_units) placing A in the loaded pose; empty: as scanned"}
  transform_b: {default: "", description: "4x4 matrix file placing B in the loaded pose; empty: as scanned"}
  transform_units: {default: "", description: "units of the matrices' translation (mm, cm, in or m, scaled to mm); empty: mm, warned about when units is not mm"}
  eps1_mm: {default: 0.01, description: "largest gap still in contact (Grabner: 0.01 mm)"}
  eps2_mm: {default: 1.0, description: "largest overlap depth still in contact (Grabner: 1 mm)"}
  normal_radius_mm: {default: 0.0, description: "closed solids: the facing rule looks along the face normals at this scale (0: each face's own)"}
  denoise_iterations: {default: 0, description: "bilateral denoising passes on both surfaces (Grabner 3.3); 0 = none"}
steps:
  - load: {path: "${surface_a}", units: "${units}", label: surface_a, max_extent_mm: 300}
  - drop_debris
  - denoise: {iterations: "${denoise_iterations}", as: {denoise_area_change: surface_a_area_change, denoise_volume_change: surface_a_volume_change, denoise_swept_volume: surface_a_swept_volume}}
  - transform: {matrix: "${transform_a}", units: "${transform_units}", mesh_units: "${units}"}
  - load: {path: "${surface_b}", units: "${units}", label: surface_b, max_extent_mm: 300}
  - drop_debris
  - denoise: {iterations: "${denoise_iterations}", as: {denoise_area_change: surface_b_area_change, denoise_volume_change: surface_b_volume_change, denoise_swept_volume: surface_b_swept_volume}}
  - transform: {matrix: "${transform_b}", units: "${transform_units}", mesh_units: "${units}"}
  - contact: {eps1_mm: "${eps1_mm}", eps2_mm: "${eps2_mm}", normal_radius_mm: "${normal_radius_mm}"}
  - render_map: {field: overlap, path: overlap_map.png, colormap: turbo, views: [auto], unit: mm}
  - save: {path: surface_a_gap.ply}
results: [contact_area, contact_fraction, max_overlap, mean_overlap, contact_centroid_x, contact_centroid_y,
          contact_centroid_z]
