# my_kernels/vertex_count.py  ->  cartpipe run ... --kernels my_kernels
from cartpipe import Input, Output, Param, kernel


@kernel("scaled_vertex_count",
        pops=[Input("mesh", keep=True, description="mesh to count (left on the stack)")],
        pushes=[Output("scaled_vertex_count", unit="count")],
        params=[Param("factor", int, 1, description="multiplier", min=1)])
def scaled_vertex_count(ctx, mesh, *, factor):
    """Number of vertices times a factor."""
    return mesh.n_vertices * factor
