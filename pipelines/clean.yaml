name: clean
description: >
  Clean one scanned surface (Grabner et al. 2007, 3.1-3.3): repair the mesh
  (duplicate vertices, degenerate and non-manifold faces, winding), drop loose
  fragments (every substantial part stays, e.g. both tibial plateaus), close its holes with surface-fitted quality patches (the
  outer border, the longest boundary loop, stays open), optionally denoise it
  with the bilateral filter (off by default), save the cleaned mesh and report
  the area before and after. The fill_holes step report lists every hole.
inputs:
  surface: {description: "a scanned surface (.ply, .stl, .obj, .off, .iv)", glob: "*.*"}
params:
  units: {default: mm, description: "units of the input file (mm; cm, in or m are scaled to mm)"}
  max_perimeter_mm: {default: 0.0, description: "holes with a longer border stay open (mm); 0 = no limit"}
  denoise_iterations: {default: 0, description: "bilateral denoising passes; 0 = no denoising"}
  sigma_c_mm: {default: 0.0, description: "denoising closeness scale (mm); 0 = the mean edge length"}
  sigma_s_mm: {default: 0.03, description: "denoising similarity scale (mm), about the noise amplitude"}
  cleaned: {default: cleaned.ply, description: "file name of the cleaned mesh under --out"}
steps:
  - load: {path: "${surface}", units: "${units}"}
  - repair
  - drop_debris
  - area: {as: area_before}
  - fill_holes: {max_perimeter_mm: "${max_perimeter_mm}"}
  - denoise: {iterations: "${denoise_iterations}", sigma_c_mm: "${sigma_c_mm}", sigma_s_mm: "${sigma_s_mm}"}
  - area: {as: area_after}
  - save: {path: "${cleaned}"}
results: [area_before, holes_filled, hole_area_added, holes_fallback, denoise_area_change, denoise_swept_volume,
          area_after]
