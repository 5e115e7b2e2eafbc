name: area
description: >
  Surface area of one scanned or segmented surface: drop loose scan fragments
  (every substantial part is kept, e.g. both tibial plateaus), then sum the
  triangle areas.
inputs:
  surface: {description: "a triangulated surface (.ply, .stl, .obj, .off, .iv)", glob: "*.*"}
params:
  units: {default: mm, description: "units of the input file (mm; cm, in or m are scaled to mm)"}
steps:
  - load: {path: "${surface}", units: "${units}"}
  - drop_debris
  - area
results: [area]
