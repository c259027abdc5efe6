"""Params in one place: validation (every field's bad values are a one-line InputError
naming the field), values given as text (``--set NAME=VALUE``), resolution by input kind
(:meth:`Params.resolve`, :data:`rigidseg.params.AUTO`), presets, and the registration's
fields (``match_*``, :class:`rigidseg.unconstrained.matching.MatchOptions`).

Stage-specific checks that a value reaches its stage stay beside the stage:
``test_sequence_stage.py`` (split and merge gains), ``test_surface.py``
(``unconstrained_boundaries``), ``test_unconstrained.py`` (``resolve("tracked")`` on real
runs), ``test_hardening.py`` (huge integers through the command line)."""
from __future__ import annotations

import dataclasses
import math

import pytest

import rigidseg
from rigidseg.unconstrained import matching
from rigidseg.errors import InputError
from rigidseg.params import AUTO, KINDS, PRESETS, Params, field_type, parse_assignment, parse_value

FIELDS = [f.name for f in dataclasses.fields(Params)]

#: field -> values its validation refuses (the range checks)
BAD = {
    "mode": ["fast", ""], "sequence": ["static"], "window": [1, 0, 2 ** 40], "motion": ["both"],
    "distance": ["l2"], "length_unit": ["m"], "edge_unit": ["mm", "bbox"], "eps": [0, -1e-3, math.inf], "min_cluster_size": [0.5, -0.1],
    "eigengap_mode": ["ratio"], "eigengap_threshold": [-1, math.nan], "max_clusters": [1],
    "num_clusters": [0, -3], "merge_threshold": [-1e-3], "skip_rigid": ["yes", 1], "rigid_tolerance": [-1],
    "recheck_growth": [-1], "recheck_frames": [-2], "cut_contrast": [-4, math.nan],
    "split_passes": [0], "boundary_factor": [0, 1.5], "boundary": ["edge"], "sequence_refine": ["magic"],
    "sequence_assign": ["weights"], "retry_eigengap_threshold": [-2], "sequence_refine_frames": [1],
    "sequence_refine_converged": [1.0, -0.1],
    "sequence_split_gain": [0.5, -1], "sequence_merge_gain": [0.5, -1], "fit_rings": [0, 11],
    "unconstrained_method": ["chain"],
    "unconstrained_boundaries": ["icp"], "unconstrained_tracking": ["drift"], "time_varying_method": ["batch"],
    "window_merge_ratio": [0.5],
    "window_merge_tolerance": [-1], "window_merge_bridges": ["no"], "window_merge_soft_ratio": [0.5, -1],
    "window_merge_gate": [1, 0.5], "switch_cost": [-1], "kmeans_restarts": [0, 1001], "seed": [-1, 2 ** 64],
    "frames": ["a:b", "1:2:0", "1:2:3:4"],
    "match_patch_radii": [(), (0.1, -0.2), "0.1"], "match_iterations_per_level": [0],
    "match_rigidity_weight": [-1], "match_robust_rigidity": [-1], "match_point_to_point_weight": [-0.1],
    "match_target_to_source_weight": [math.inf], "match_max_normal_angle_deg": [0, 181],
    "match_max_distance_factor": [0], "match_prediction": ["linear"],
}


def test_every_field_has_bad_values_here():
    assert sorted(BAD) == sorted(FIELDS)


def test_every_field_has_a_unit_that_does_not_depend_on_the_model():
    from rigidseg.params import INVARIANT, UNITS

    assert sorted(UNITS) == sorted(FIELDS)
    assert {name: u for name, u in UNITS.items() if u not in INVARIANT} == {}
    # a field with a length in it must say which length: never the model's own units
    lengths = {name for name, u in UNITS.items() if "area" in u or u == "motion distance"}
    assert {"min_cluster_size", "rigid_tolerance", "window_merge_tolerance", "eps", "merge_threshold",
            "match_patch_radii"} <= lengths


def one_line_error(name, **values):
    with pytest.raises(InputError) as exc:
        Params(**values).validate()
    message = str(exc.value)
    assert name in message and "\n" not in message, message
    return message


@pytest.mark.parametrize("name", FIELDS)
def test_bad_values_are_one_line_errors_naming_the_field(name):
    extra = {"mode": "global"} if name == "num_clusters" else {}  # num_clusters is for global mode
    for value in BAD[name]:
        one_line_error(name, **extra, **{name: value})


@pytest.mark.parametrize("name", FIELDS)
def test_values_of_another_type_are_one_line_errors_naming_the_field(name):
    one_line_error(name, **{name: object()})
    kind, _ = field_type(name)
    if name != "frames":  # frames=3 is read as "3", one frame
        one_line_error(name, **{name: 3 if kind is str else "3"})  # a number for a string and back


def test_defaults_and_presets_are_valid_and_num_clusters_needs_global_mode():
    Params().validate()
    for name in PRESETS:
        Params.preset(name).validate()
    assert "global mode" in one_line_error("num_clusters", num_clusters=4)
    assert Params(mode="global", num_clusters=4).validate().num_clusters == 4


# ----------------------------------------------------------------------------- values as text
@pytest.mark.parametrize("text, value", [
    ("window=7", 7), ("eps=1e-4", 1e-4), ("skip_rigid=false", False), ("window_merge_bridges=yes", True),
    ("recheck_frames=none", None), ("recheck_frames=4", 4), ("sequence_merge_gain=2", 2.0),
    ("mode=global", "global"), ("frames=1:5", "1:5"), ("match_patch_radii=0,0.1,0.05", (0.0, 0.1, 0.05)),
    ("match_patch_radii=[0, 0.2]", (0.0, 0.2)), ("min-cluster-size=0.02", 0.02), ("match_prediction=none", "none"),
])
def test_values_given_as_text_take_their_field_type(text, value):
    name, parsed = parse_assignment(text)
    assert parsed == value and type(parsed) is type(value)
    Params(**{name: parsed}).validate()


@pytest.mark.parametrize("text, fragments", [
    ("window=abc", ("window", "an integer", "'abc'")), ("window=2.5", ("window", "an integer")),
    ("eps=small", ("eps", "a number")), ("skip_rigid=maybe", ("skip_rigid", "true or false")),
    ("recheck_frames=x", ("recheck_frames", "an integer or none")),
    ("match_patch_radii=a,b", ("match_patch_radii", "comma-separated numbers")),
    ("windw=5", ("windw", "did you mean 'window'")), ("window", ("NAME=VALUE",)), ("=3", ("NAME=VALUE",)),
])
def test_bad_text_is_a_one_line_error_naming_the_field_and_type(text, fragments):
    with pytest.raises(InputError) as exc:
        parse_assignment(text)
    assert "\n" not in str(exc.value)
    for f in fragments:
        assert f in str(exc.value), str(exc.value)


def test_unknown_keyword_of_segment_names_the_nearest_field():
    with pytest.raises(InputError, match="did you mean 'window'"):
        rigidseg.segment([], windw=5)
    with pytest.raises(InputError, match="did you mean 'match_prediction'"):
        rigidseg.segment([], match_predicton="none")


def test_summary_round_trip_keeps_every_value():
    import json

    p = Params(mode="global", window=7, recheck_frames=3, match_patch_radii=(0.0, 0.1), match_prediction="none")
    again = Params.from_dict(json.loads(json.dumps(p.to_dict())))  # tuples come back as lists
    assert again == p and isinstance(again.match_patch_radii, tuple)
    with pytest.raises(InputError, match="unknown parameter"):
        Params.from_dict({"windw": 3})


# ----------------------------------------------------------------------------- resolution
@pytest.mark.parametrize("kind", KINDS)
def test_resolve_leaves_no_auto_value_and_is_idempotent(kind):
    p = Params().resolve(kind)
    for name, value in AUTO[kind].items():
        assert getattr(p, name) == value
    assert None not in (p.recheck_frames, p.sequence_merge_gain, p.window_merge_soft_ratio, p.eigengap_threshold,
                        p.sequence_refine_converged)
    assert p.sequence_assign == ("rigid" if kind == "transfer" else "skinning")
    assert p.resolve(kind) == p
    # registration noise compresses the spectrum and keeps boundary vertices moving
    unconstrained = kind != "dynamic"
    assert (p.eigengap_threshold < AUTO["dynamic"]["eigengap_threshold"]) == unconstrained
    assert (p.sequence_refine_converged > AUTO["dynamic"]["sequence_refine_converged"]) == unconstrained
    assert (p.sequence == "dynamic") if kind == "tracked" else (p.sequence == "auto")


@pytest.mark.parametrize("kind", KINDS)
def test_resolve_keeps_explicit_values(kind):
    given = dict(recheck_frames=0, sequence_merge_gain=2.0, window_merge_soft_ratio=3.0, sequence_assign="rigid",
                 fit_rings=2, eigengap_threshold=2.5, sequence_refine_converged=0.01)
    p = Params(**given).resolve(kind)
    assert {name: getattr(p, name) for name in given} == given


def test_retired_fields_name_their_replacement_and_old_summaries_keep_their_values(tmp_path):
    import json

    from rigidseg.params import RETIRED

    for old, new in RETIRED.items():
        with pytest.raises(InputError, match=f"{old}.*removed: " + (f"set '{new}'" if new else "it changed no result")):
            Params.from_dict({old: 2})
        assert old not in FIELDS
    # an earlier release's summary of an unconstrained run: the values its kind used
    resolved = {**Params().resolve("tracked").to_dict(), "unconstrained_eigengap_threshold": 2.0}
    given = {**Params().to_dict(), "eigengap_threshold": 3.0, "unconstrained_eigengap_threshold": 2.0,
             "unconstrained_fit_rings": None, "unconstrained_refine_converged": 0.005, "rigid_join": True}
    (tmp_path / "summary.json").write_text(json.dumps({"params": given, "resolved_params": resolved}))
    again = Params.from_summary(tmp_path)
    assert (again.eigengap_threshold, again.sequence_refine_converged) == (2.0, 0.005)
    assert again.resolve("tracked") == Params().resolve("tracked")


def test_resolve_refuses_an_unknown_kind():
    with pytest.raises(InputError, match="kind must be one of dynamic, tracked, transfer"):
        Params().resolve("unconstrained")


def test_presets_and_changes_on_top():
    assert Params.preset("default") == Params()
    paper = Params.preset("paper")
    for name, value in PRESETS["paper"].items():
        assert getattr(paper, name) == value
    assert Params.preset("paper", window=7).window == 7 and Params.preset("paper", window=7).time_varying_method \
        == "stream"
    assert paper.resolve("dynamic").sequence_merge_gain == 0.0  # a preset's explicit value survives resolve
    with pytest.raises(InputError, match="preset must be one of default, paper"):
        Params.preset("report")


def cli_params(*argv):
    from rigidseg.cli import build_parser
    from rigidseg.cli.segment import params_from_args

    return params_from_args(build_parser().parse_args(["segment", "in", "--out", "out", *map(str, argv)]))


def test_command_line_preset_params_and_set_in_order(tmp_path, capsys):
    import json

    p = cli_params("--preset", "paper", "--set", "window=7", "--mode", "global", "--set", "match_prediction=none")
    assert p == Params.preset("paper", window=7, mode="global", match_prediction="none")
    assert cli_params("--window", "3", "--set", "window=4").window == 4  # the later value wins
    assert cli_params("--set", "window=4", "--window", "3").window == 3
    old = cli_params("--merge-threshold", "0.002", "--no-skip-rigid", "--prediction", "none")
    assert (old.merge_threshold, old.skip_rigid, old.match_prediction) == (0.002, False, "none")
    assert capsys.readouterr().err.count("is deprecated") == 3
    (tmp_path / "summary.json").write_text(json.dumps({"params": {"window": 6, "mode": "global"}}))
    p = cli_params("--params", tmp_path / "summary.json", "--set", "seed=2")
    assert (p.window, p.mode, p.seed) == (6, "global", 2)
    with pytest.raises(InputError, match="either --params or --preset"):
        cli_params("--params", tmp_path / "summary.json", "--preset", "paper")
    with pytest.raises(InputError, match="did you mean 'window'"):
        cli_params("--set", "windw=3")
    with pytest.raises(InputError, match="window must be an integer"):
        cli_params("--window", "many")


# ----------------------------------------------------------------------------- registration
def test_match_fields_are_the_registration_options():
    p = Params()
    options = matching.MatchOptions.from_params(p)
    defaults = matching.MatchOptions()
    for f in dataclasses.fields(matching.MatchOptions):
        if f.name != "threads":  # how many cores, not what is computed
            assert getattr(p, f"match_{f.name}") == getattr(defaults, f.name) == getattr(options, f.name), f.name
    assert {f"match_{f.name}" for f in dataclasses.fields(matching.MatchOptions)} - set(FIELDS) == {"match_threads"}
    changed = matching.MatchOptions.from_params(p.replace(match_prediction="none", match_rigidity_weight=0.5),
                                                threads=1)
    assert (changed.prediction, changed.rigidity_weight, changed.threads) == ("none", 0.5, 1)


def test_segment_registers_with_the_match_fields(monkeypatch):
    """rigidseg.segment hands the registration the match_* fields it was given (the same
    options the command line records), unless match_options is passed."""
    from rigidseg.datasets import remesh
    from rigidseg.unconstrained import segment as unconstrained_segment
    from rigidseg.unconstrained.matching import MatchOptions
    from rigidseg.datasets.synthetic import articulated_figure

    seen = []

    class Seen(Exception):
        pass

    def spy(seq, params, progress, **matching):
        seen.append(matching["match_options"])
        raise Seen

    monkeypatch.setattr(unconstrained_segment, "segment_unconstrained", spy)
    fig = articulated_figure(num_vertices=300, num_frames=2, seed=1)
    frames = [remesh.retriangulate(v, fig.faces, 280 + 20 * k, seed=k) for k, v in enumerate(fig.vertices)]
    frames = [(fr.vertices, fr.faces) for fr in frames]
    for kwargs, want in [({"match_prediction": "none", "match_rigidity_weight": 0.7},
                          MatchOptions(prediction="none", rigidity_weight=0.7)),
                         ({"match_options": MatchOptions(iterations_per_level=2)}, MatchOptions(iterations_per_level=2))]:
        with pytest.raises(Seen):
            rigidseg.segment(frames, sequence="unconstrained", window=2, **kwargs)
        assert seen[-1] == want


def test_summary_records_the_resolved_values_beside_the_given_ones():
    from rigidseg.datasets import remesh
    from rigidseg.datasets.synthetic import articulated_figure

    fig = articulated_figure(num_vertices=300, num_frames=4, seed=1)
    dynamic = rigidseg.segment(fig.vertices, faces=fig.faces, mode="global", window=3).summary()
    assert dynamic["params"]["window_merge_soft_ratio"] is None and dynamic["params"]["recheck_frames"] is None
    assert dynamic["resolved_params"] == Params(mode="global", window=3).resolve("dynamic").to_dict()
    assert dynamic["resolved_params"]["window_merge_soft_ratio"] == AUTO["dynamic"]["window_merge_soft_ratio"]
    frames = [remesh.retriangulate(v, fig.faces, 280 + 20 * k, seed=k) for k, v in enumerate(fig.vertices)]
    for method in ("track", "transfer"):
        seg = rigidseg.segment([(f.vertices, f.faces) for f in frames], mode="global", window=3,
                               unconstrained_method=method)
        resolved = seg.summary()["resolved_params"]
        kind = "tracked" if method == "track" else "transfer"
        assert resolved["recheck_frames"] == AUTO[kind]["recheck_frames"]
        assert resolved["sequence"] == "auto"  # as given: the stages' own value is internal
