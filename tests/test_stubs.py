"""The type stub of the Rust extension matches the built module (regenerate it with
``python3 scripts/gen_stubs.py`` after changing the binding), and every name in it is typed."""

import ast
import importlib.util
import types
from pathlib import Path

import pytest

from hiball import _hiball

ROOT = Path(__file__).resolve().parents[1]
STUB = ROOT / "python" / "hiball" / "_hiball.pyi"


def _gen():
    spec = importlib.util.spec_from_file_location("gen_stubs", ROOT / "scripts" / "gen_stubs.py")
    gen = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(gen)
    return gen


def test_stub_is_up_to_date():
    stub = STUB.read_text()
    assert stub == _gen().generate(_hiball), "python/hiball/_hiball.pyi is stale: run python3 scripts/gen_stubs.py"


def test_stub_parses():
    ast.parse(STUB.read_text())


def test_stub_has_no_any():
    tree = ast.parse(STUB.read_text())
    names = {n.id for n in ast.walk(tree) if isinstance(n, ast.Name)} | {
        a.name for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) for a in n.names
    }
    assert "Any" not in names, "the stub uses Any; give the binding's entry in scripts/gen_stubs.py its real type"


def _fake_module(**members):
    """A module like the extension, with only the given members (and the real module's entries
    in the table marked used so that only the fake's mismatches are reported)."""
    m = types.ModuleType("fake")
    for k, v in members.items():
        setattr(m, k, v)
    return m


def _errors(gen, module):
    with pytest.raises(gen.StubError) as info:
        gen.generate(module)
    return str(info.value)


def test_an_untyped_binding_function_fails_saying_what_to_add():
    gen = _gen()

    def brand_new_function(lab, seed=1):  # stands in for a new #[pyfunction] with no entry
        return None

    brand_new_function.__text_signature__ = "(lab, seed=1)"
    msg = _errors(gen, _fake_module(brand_new_function=brand_new_function))
    assert 'brand_new_function: no types; add  "brand_new_function": "(lab: TYPE, seed: TYPE = ...) -> TYPE",' in msg
    assert "scripts/gen_stubs.py" in msg


def test_a_new_method_property_and_constant_fail_too():
    gen = _gen()

    # A class whose one method is a real binding method (a `method_descriptor`, `($self, dt_s)`).
    Widget = type("Widget", (), {"spin": vars(_hiball.Lab)["wait"], "__text_signature__": None})
    msg = _errors(gen, _fake_module(Widget=Widget, NEW_CONSTANT=3))
    assert 'Widget.spin: no types; add  "Widget.spin": "(self, dt_s: TYPE) -> TYPE"' in msg
    assert 'NEW_CONSTANT: no type for this property; add  "NEW_CONSTANT": "TYPE"' in msg


def test_a_changed_signature_fails_naming_the_entry():
    gen = _gen()

    def simulate(lab, tracker_config_json=None, run_options_json=None, led_database_json=None, camera=None, site=None):
        return None

    simulate.__text_signature__ = "(lab, tracker_config_json=None, run_options_json=None, led_database_json=None, camera=None, site=None)"
    msg = _errors(gen, _fake_module(simulate=simulate))
    assert "simulate: TYPES says" in msg and "site=None" in msg


def test_entries_for_names_the_module_lost_are_reported():
    msg = _errors(_gen(), _fake_module())
    assert "Lab.measure: in TYPES but not in the built module; remove it" in msg


def test_a_none_default_needs_a_type_that_admits_none():
    gen = _gen()

    def read_tum(path=None):  # the table says `path: StrPath`; a binding default of None must show
        return None

    read_tum.__text_signature__ = "(path=None)"
    msg = _errors(gen, _fake_module(read_tum=read_tum))
    assert "read_tum: TYPES says" in msg  # the default appeared: the parameters differ
    gen.TYPES = dict(gen.TYPES, read_tum="(path: StrPath = ...) -> Trajectory")
    msg = _errors(gen, _fake_module(read_tum=read_tum))
    assert "read_tum: parameter 'path' defaults to None in the binding; its type in TYPES must admit None" in msg
