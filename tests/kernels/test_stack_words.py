"""dup, swap, drop, over, pick on the live stack, through the executor."""

import textwrap

import trimesh

from tests.conftest import grid_patch, icosphere_mesh


def test_stack_words_reorder_meshes(cli, tmp_path):
    small, large = tmp_path / "small.ply", tmp_path / "large.ply"
    trimesh.Trimesh(grid_patch(n=2, size=1).vertices, grid_patch(n=2, size=1).faces).export(small)
    sphere = icosphere_mesh(subdivisions=2)
    trimesh.Trimesh(sphere.vertices, sphere.faces).export(large)
    pipeline = tmp_path / "words.yaml"
    pipeline.write_text(textwrap.dedent("""\
        inputs: {small: a, large: b}
        steps:
          - load: {path: "${small}", min_extent_mm: 1}  # a 1 mm test patch
          - load: {path: "${large}"}
          - swap                      # [large, small]
          - area: {as: top_after_swap}
          - over                      # [large, small, large]
          - area: {as: top_after_over}
          - drop                      # [large, small]
          - dup                       # [large, small, small]
          - area: {as: top_after_dup}
          - pick: {label: large}      # [large, small, small, large]
          - volume: {as: picked_volume}
        results: [top_after_swap, top_after_over, top_after_dup, picked_volume]
        """))
    results = cli("run", pipeline, small, large, "--json", check_json=True)["results"]
    assert results["top_after_swap"]["value"] == results["top_after_dup"]["value"] == 1.0
    assert results["top_after_over"]["value"] > 100
    assert results["picked_volume"]["value"] > 0
