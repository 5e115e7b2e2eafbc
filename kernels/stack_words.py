"""Stack words: ``dup``, ``swap``, ``drop``, ``over`` and ``pick`` (by label).

They move meshes only: scalars are taken by name, so they never need shuffling.
Meshes are immutable values, so a duplicated mesh is shared, not copied.
"""

from __future__ import annotations

from cartpipe import Input, Output, Param, kernel


@kernel("dup", pops=[Input("mesh")], pushes=[Output("mesh", like="mesh"), Output("copy", like="mesh")])
def dup(ctx, mesh):
    """Push the top mesh again: ``( a -- a a )``."""
    return mesh, mesh


@kernel("swap", pops=[Input("below"), Input("top")], pushes=[Output("top", like="top"), Output("below", like="below")])
def swap(ctx, below, top):
    """Exchange the two top meshes: ``( a b -- b a )``."""
    return top, below


@kernel("drop", pops=[Input("mesh")])
def drop(ctx, mesh):
    """Discard the top mesh: ``( a -- )``."""


@kernel("over", pops=[Input("below"), Input("top")],
        pushes=[Output("below", like="below"), Output("top", like="top"), Output("copy", like="below")])
def over(ctx, below, top):
    """Push a copy of the second mesh: ``( a b -- a b a )``."""
    return below, top, below


@kernel("pick", params=[Param("label", str, description="label of the mesh to copy to the top")], stack_word=True)
def pick(stack, *, label):
    """Push the topmost mesh with this label again (e.g. ``pick: {label: bone}``).

    Labels come from ``load`` (the input name) or a step's ``as:``. An unknown
    label is reported by ``cartpipe validate`` with the labels on the stack.
    """
    stack.push(stack.find_mesh(label))
