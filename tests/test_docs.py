"""docs/parameters.md is generated from rigidseg.Params and must not drift from it."""
from __future__ import annotations

import importlib.util
import pathlib

DOCS = pathlib.Path(__file__).resolve().parents[1] / "docs"


def _generator():
    spec = importlib.util.spec_from_file_location("make_parameters", DOCS / "make_parameters.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_parameters_page_matches_params():
    """Regenerate the page; the committed one must be identical."""
    expected = _generator().render()
    committed = (DOCS / "parameters.md").read_text()
    assert committed == expected, (
        "docs/parameters.md is out of date with rigidseg.Params: "
        "run `python docs/make_parameters.py` and commit the result")


def test_every_field_is_on_the_page():
    """Each Params field has a row, a section and a description from the docstring."""
    import dataclasses

    from rigidseg import Params

    gen = _generator()
    page = gen.render()
    docs = gen.attribute_docs(Params.__doc__)
    for field in dataclasses.fields(Params):
        assert f"### {field.name}\n" in page
        assert f"[`{field.name}`](#{field.name})" in page
        assert field.name in docs, f"Params.{field.name} has no description in the Attributes section"


def test_resolved_values_and_preset_are_shown():
    """The page's resolved cells and paper cells are the values of resolve() and PRESETS."""
    from rigidseg.params import AUTO, PRESETS

    gen = _generator()
    page = gen.render()
    for kind, values in AUTO.items():
        for name, value in values.items():
            assert f"| `{name}` |" in page and f"`{gen.shown(value)}`" in page
    for name, value in PRESETS["paper"].items():
        row = next(line for line in page.splitlines() if line.startswith(f"| [`{name}`]"))
        assert row.rstrip().endswith(f"`{gen.shown(value)}` |"), row
