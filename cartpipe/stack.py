"""The stack, shared by the static check (on value *types*) and the executor (on values).

Meshes form an ordered stack; scalars are pushed in order too but are taken by
name (the topmost scalar of that name), so a measurement step in between never
shifts what a later kernel reads. Both the static check and the executor move
values with the same code, so what ``cartpipe validate`` accepts is what runs.
"""

from __future__ import annotations

from dataclasses import dataclass

from cartpipe.values import Mesh, Scalar


@dataclass(frozen=True)
class MeshType:
    """What the static check knows about a mesh on the stack: its label and fields."""

    label: str
    fields: frozenset = frozenset()


@dataclass(frozen=True)
class ScalarType:
    name: str
    step: int


class StackError(Exception):
    """An underflow or type mismatch; the caller adds file, line and step."""

    def __init__(self, message, hint=None):
        super().__init__(message)
        self.hint = hint


class Stack:
    """Meshes (positional) and scalars (by name) of a running or simulated pipeline."""

    def __init__(self):
        self.meshes: list = []
        self.scalars: list = []

    # Reading -----------------------------------------------------------------
    def describe(self) -> str:
        meshes = ", ".join(m.label for m in self.meshes) or "no meshes"
        return f"[{meshes}]"

    def find_mesh(self, label):
        for mesh in reversed(self.meshes):
            if mesh.label == label:
                return mesh
        labels = ", ".join(m.label for m in self.meshes) or "none"
        raise StackError(f"no mesh labelled {label!r} on the stack (labels: {labels})")

    def take(self, spec):
        """Take a kernel's inputs off the stack, in declaration order.

        Returns
        -------
        list
            One value per ``spec.pops`` entry. Inputs declared ``keep`` stay on the stack.
        """
        mesh_ports = [p for p in spec.pops if p.kind is Mesh]
        scalar_ports = [p for p in spec.pops if p.kind is Scalar]
        if len(self.meshes) < len(mesh_ports):
            wanted = ", ".join(p.name for p in mesh_ports)
            raise StackError(
                f"needs {len(mesh_ports)} mesh(es) ({wanted}) but the stack holds "
                f"{len(self.meshes)} {self.describe()}",
                hint="load more meshes or dup/over before this step",
            )
        top = self.meshes[len(self.meshes) - len(mesh_ports):]
        for port, mesh in zip(mesh_ports, top):
            missing = [f for f in port.requires_fields if f not in _fields_of(mesh)]
            if missing:
                raise StackError(
                    f"{port.name} mesh {mesh.label!r} has no vertex field {', '.join(map(repr, missing))}",
                    hint="run a kernel that adds it first (e.g. `distance` adds 'distance')",
                )
        scalar_positions = []
        for port in scalar_ports:
            position = self._scalar_position(port.name, exclude=scalar_positions)
            if position is None:
                present = ", ".join(s.name for s in self.scalars) or "none"
                raise StackError(f"needs the scalar {port.name!r} on the stack (scalars present: {present})",
                                 hint="a step that pushes it must come first, or rename with `as:`")
            scalar_positions.append(position)

        taken_meshes = iter(top)
        taken_scalars = iter(scalar_positions)
        values = []
        for port in spec.pops:
            if port.kind is Mesh:
                values.append(next(taken_meshes))
            else:
                values.append(self.scalars[next(taken_scalars)])
        kept_meshes = [mesh for port, mesh in zip(mesh_ports, top) if port.keep]
        del self.meshes[len(self.meshes) - len(mesh_ports):]
        self.meshes.extend(kept_meshes)
        dropped = {pos for port, pos in zip(scalar_ports, scalar_positions) if not port.keep}
        self.scalars = [s for i, s in enumerate(self.scalars) if i not in dropped]
        return values

    def _scalar_position(self, name, exclude):
        for i in range(len(self.scalars) - 1, -1, -1):
            if i not in exclude and self.scalars[i].name == name:
                return i
        return None

    def push(self, value):
        if isinstance(value, (Mesh, MeshType)):
            self.meshes.append(value)
        else:
            self.scalars.append(value)


def _fields_of(mesh):
    return mesh.fields if isinstance(mesh, MeshType) else mesh.vertex_fields


def output_names(spec, rename) -> list:
    """The names/labels a step's outputs get after its ``as:``.

    Raises
    ------
    StackError
        When ``as`` is ambiguous or names an output the kernel does not push.
    """
    names = [o.name for o in spec.pushes]
    if rename is None:
        return names
    if isinstance(rename, str):
        if len(names) != 1:
            listed = ", ".join(names) or "nothing"
            raise StackError(f"`as: {rename}` is ambiguous: the kernel pushes {listed}",
                             hint="write `as: {output: new_name}`")
        return [rename]
    unknown = [k for k in rename if k not in names]
    if unknown:
        raise StackError(f"`as` names {unknown[0]!r}, which {spec.name} does not push (it pushes {', '.join(names)})")
    return [rename.get(n, n) for n in names]
