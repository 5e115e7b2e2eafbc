name: area
description: >
  Surface area of one scanned or segmented surface: keep its largest connected
  component (drop loose scan fragments), then sum the triangle areas.
inputs:
  surface: {description: "a triangulated surface (.ply, .stl, .obj, .off, .iv)", glob: "*.*"}
params:
  units: {default: mm, description: "units of the input file (mm; m or cm are scaled to mm)"}
steps:
  - load: {path: "${surface}", units: "${units}"}
  - largest_component
  - area
results: [area]
