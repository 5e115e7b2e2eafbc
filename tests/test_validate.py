"""The static check: every error class the engine issue names, with its YAML line."""

from __future__ import annotations

import textwrap

import pytest

from cartpipe.check import check, parse_overrides
from cartpipe.errors import PipelineError
from cartpipe.pipeline import load_pipeline
from cartpipe.registry import default_registry


def write(tmp_path, text, name="p.yaml"):
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


def errors_of(tmp_path, text, overrides=None):
    pipeline = load_pipeline(write(tmp_path, text))
    return check(pipeline, default_registry(), overrides).errors


HEADER = """\
name: t
inputs:
  a: {description: first, glob: "*a*"}
  b: {description: second}
params:
  units: mm
steps:
"""


def test_valid_pipeline_has_no_errors(tmp_path):
    assert errors_of(tmp_path, HEADER + """\
  - load: {path: "${a}", units: "${units}"}
  - load: {path: "${b}"}
  - swap
  - area: {as: b_area}
results: [b_area]
""") == []


@pytest.mark.parametrize("step, line, words", [
    ("  - lod: {path: x.ply}", 9, ["unknown kernel 'lod'", "did you mean 'load'"]),
    ("  - load: {path: x.ply, unit: m}", 9, ["no parameter 'unit'", "did you mean 'units'"]),
    ("  - load: {path: x.ply, units: 3}", 9, ["units", "expects a str"]),
    ("  - load: {path: x.ply, units: km}", 9, ["must be one of mm, cm, in, m"]),
    ("  - load: {path: '${cartilage}'}", 9, ["${cartilage} is not a pipeline param or input"]),
    ("  - swap", 9, ["stack check", "needs 2 mesh(es)", "holds 1"]),
    ("  - volume: {as: v}\n  - area: {as: [1]}", 10, ["'as' is a name or a mapping"]),
    # A format save cannot write was found only after the whole run, naming a staging path.
    ("  - save: {path: out.xyz}", 9, ["must end in .ply, .vtp, .stl, .obj, .off", "out.xyz"]),
    ("  - render_map: {path: map.jpg}", 9, ["must end in .png, .pdf, .svg"]),
])
def test_each_error_names_its_line(tmp_path, step, line, words):
    text = HEADER + '  - load: {path: "${a}"}\n' + step + "\n"
    errors = errors_of(tmp_path, text) if "as: [1]" not in step else None
    if errors is None:
        with pytest.raises(PipelineError) as info:
            load_pipeline(write(tmp_path, text))
        errors = [info.value]
    assert errors, "expected an error"
    message = str(errors[0])
    assert f"p.yaml:{line}" in message
    for word in words:
        assert word in message


def test_two_meshes_from_a_stack_of_one_is_underflow_at_that_step(tmp_path):
    errors = errors_of(tmp_path, HEADER + '  - load: {path: "${a}"}\n  - area\n  - over\n')
    assert len(errors) == 1
    assert "step 3 (over)" in str(errors[0]) and "p.yaml:10" in str(errors[0])


def test_all_errors_are_reported_not_just_the_first(tmp_path):
    errors = errors_of(tmp_path, HEADER + "  - lod: {path: x}\n  - area: {sclae: 2}\n")
    assert len(errors) == 2
    assert ":8" in str(errors[0]) and ":9" in str(errors[1])


def test_missing_field_is_a_type_mismatch(tmp_path):
    from cartpipe import Input, kernel

    registry = default_registry()
    if "needs_distance" not in registry:
        @kernel("needs_distance", pops=[Input("mesh", requires_fields=("distance",))])
        def needs_distance(ctx, mesh):
            """Test kernel that needs a distance field."""

    pipeline = load_pipeline(write(tmp_path, HEADER + '  - load: {path: "${a}"}\n  - needs_distance\n'))
    errors = check(pipeline, registry).errors
    assert "no vertex field 'distance'" in str(errors[0]) and ":9" in str(errors[0])


def test_pick_unknown_label_is_caught_statically(tmp_path):
    errors = errors_of(tmp_path, HEADER + '  - load: {path: "${a}"}\n  - pick: {label: bone}\n')
    assert "no mesh labelled 'bone'" in str(errors[0]) and "labels: a" in str(errors[0])


def test_results_must_be_pushed_once(tmp_path):
    errors = errors_of(tmp_path, HEADER + '  - load: {path: "${a}"}\n  - area\n  - area\nresults: [area, volume]\n')
    text = " | ".join(map(str, errors))
    assert "'volume' is never pushed" in text and "pushed by steps 2 and 3" in text


def test_scalar_inputs_are_taken_by_name(tmp_path):
    from cartpipe import Input, Output, Scalar, kernel

    registry = default_registry()
    if "double_area" not in registry:
        @kernel("double_area", pops=[Input("area", kind=Scalar)], pushes=[Output("doubled", unit="mm^2")])
        def double_area(ctx, area):
            """Test kernel popping a scalar by name."""
            return 2 * area.value

    ok = HEADER + '  - load: {path: "${a}"}\n  - area\n  - largest_component\n  - double_area\n'
    assert errors_of(tmp_path, ok) == []
    bad = HEADER + '  - load: {path: "${a}"}\n  - double_area\n'
    assert "needs the scalar 'area'" in str(errors_of(tmp_path, bad)[0])


def test_set_overrides_are_typed_and_checked(tmp_path):
    assert parse_overrides(["d0_mm=2.5", "units=m", "flag=true"]) == {"d0_mm": 2.5, "units": "m", "flag": True}
    errors = errors_of(tmp_path, HEADER + '  - load: {path: "${a}", units: "${units}"}\n', {"units": "km"})
    assert "must be one of mm, cm, in, m" in str(errors[0])
    errors = errors_of(tmp_path, HEADER + '  - load: {path: "${a}"}\n', {"unitz": "m"})
    assert "no param 'unitz'" in str(errors[0]) and "did you mean 'units'" in str(errors[0])


@pytest.mark.parametrize("text, words", [
    ("name: x\nsteps: []\n", "non-empty list"),
    ("name: x\n", "no 'steps'"),
    ("name: x\nstepz: [area]\nsteps: [area]\n", "unknown top-level key 'stepz'"),
    ("steps:\n  - !!python/object:os.system {}\n", "not allowed"),
    ("a: &x [1]\nsteps: *x\n", "aliases"),
    ("steps: [area\n", "YAML syntax error"),
    ("steps:\n  - area: {x: 1}\n    volume: {}\n", "one kernel per step"),
    ("steps: [area]\nsteps: [volume]\n", "appears twice"),
])
def test_malformed_pipelines(tmp_path, text, words):
    with pytest.raises(PipelineError) as info:
        load_pipeline(write(tmp_path, text))
    assert words in str(info.value)


def test_billion_laughs_fails_fast(tmp_path):
    bomb = "a: &a [x, x, x, x, x, x, x, x, x]\n" + "".join(
        f"{chr(98 + i)}: &{chr(98 + i)} [*{chr(97 + i)}, *{chr(97 + i)}, *{chr(97 + i)}, *{chr(97 + i)}]\n"
        for i in range(20)) + "steps: [area]\n"
    with pytest.raises(PipelineError, match="aliases"):
        load_pipeline(write(tmp_path, bomb))


def test_deep_nesting_fails_fast(tmp_path):
    with pytest.raises(PipelineError, match="nested more than"):
        load_pipeline(write(tmp_path, "steps: " + "[" * 200 + "]" * 200 + "\n"))


def test_shipped_pipelines_validate():
    from tests.conftest import REPO

    for path in sorted((REPO / "pipelines").glob("*.yaml")):
        result = check(load_pipeline(path), default_registry())
        assert result.errors == [], f"{path.name}: {result.errors}"


@pytest.mark.parametrize("both, errors_expected", [(True, 0), (False, 1)])
def test_fields_a_parameter_turns_off_are_known_statically(tmp_path, both, errors_expected):
    # distance with both: false leaves the reference without distance fields, which
    # trim_correspondence needs on both meshes.
    steps = ('  - load: {path: "${a}"}\n  - load: {path: "${b}"}\n'
             f'  - distance: {{both: {str(both).lower()}}}\n  - trim_correspondence\n')
    errors = errors_of(tmp_path, HEADER + steps)
    assert len(errors) == errors_expected
    assert all("no vertex field 'distance'" in str(e) and "trim_correspondence" in str(e) for e in errors)


def test_thickness_fields_follow_the_measured_surface(tmp_path):
    steps = ('  - load: {path: "${a}"}\n  - load: {path: "${b}"}\n'
             '  - thickness: {from: cartilage}\n  - thickness_stats\n')
    errors = errors_of(tmp_path, HEADER + steps)
    # The bone is on top and has no thickness field: the cartilage carries it.
    assert "no vertex field 'thickness'" in str(errors[0])
    fixed = steps.replace("  - thickness_stats\n", "  - swap\n  - thickness_stats\n")
    assert not errors_of(tmp_path, HEADER + fixed)


def test_a_step_with_a_wrong_parameter_adds_no_stack_error_after_it(tmp_path):
    # `load: {unitz: m}` then `area`: a second error said area's stack was empty, although load was there.
    path = tmp_path / "t.yaml"
    path.write_text('name: t\ninputs:\n  surface: {glob: "*.*"}\nsteps:\n  - load: {path: "${surface}", unitz: m}\n'
                    "  - area\nresults: [area]\n")
    result = check(load_pipeline(path), default_registry())
    messages = [str(error) for error in result.errors]
    assert len(messages) == 1 and "no parameter 'unitz'" in messages[0]


def test_a_text_param_set_to_a_word_yaml_reads_as_a_number_keeps_the_word(tmp_path):
    text = """
        inputs:
          surface: {glob: "*.ply"}
        params:
          label: {default: "surface"}
          d0_mm: {default: 2.0}
        steps:
          - load: {path: "${surface}", label: "${label}"}
          - area
    """
    assert errors_of(tmp_path, text, parse_overrides(["label=nan"])) == []
    assert any("NaN or Inf" in str(e) for e in errors_of(tmp_path, text, parse_overrides(["d0_mm=nan"])))


def test_an_unclosed_placeholder_is_named_at_its_line(tmp_path):
    # `path: "${surface"` passed validate and failed at run time as a file named '${surface'.
    errors = errors_of(tmp_path, """
        inputs:
          surface: {glob: "*.ply"}
        steps:
          - load: {path: "${surface"}
          - area
    """)
    assert len(errors) == 1 and "opens a ${...} it does not close" in str(errors[0]) and errors[0].line == 5


def test_yaml_1_1_number_forms_on_the_command_line_are_not_reinterpreted():
    # YAML 1.1 read --set max_mm=0x10 as 16, 010 as 8 and 1:30 as 90: typos taken as other numbers.
    assert parse_overrides(["max_mm=0x10"])["max_mm"] == "0x10"  # refused by a numeric param
    assert parse_overrides(["max_mm=1:30"])["max_mm"] == "1:30"
    assert parse_overrides(["max_mm=010"])["max_mm"] == 10  # decimal, as typed
    assert parse_overrides(["max_mm=0.05"])["max_mm"] == 0.05 and parse_overrides(["n=12"])["n"] == 12
