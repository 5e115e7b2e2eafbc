name: vertex-count
description: The vertex count of a surface, times a factor (the kernel of docs/examples/my_kernels).
inputs:
  surface: {description: "any mesh", glob: "*"}
params:
  factor: {default: 2, description: "multiplier"}
steps:
  - load: {path: "${surface}"}
  - scaled_vertex_count: {factor: "${factor}"}
results: [scaled_vertex_count]
