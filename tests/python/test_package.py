"""The package's surface: the type stubs describe what the module exports, and it has docs."""

import ast
from pathlib import Path

import d3former

STUB = Path(d3former.__file__).with_name("__init__.pyi")


def stub_names():
    tree = ast.parse(STUB.read_text())
    names = set()
    for node in tree.body:
        if isinstance(node, (ast.FunctionDef, ast.ClassDef)):
            names.add(node.name)
        elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            names.add(node.target.id)
    return names, tree


def test_stubs_cover_every_export():
    names, tree = stub_names()
    assert set(d3former.__all__) <= names, set(d3former.__all__) - names
    classes = {n.name: n for n in tree.body if isinstance(n, ast.ClassDef)}
    for cls in ["Registration", "Registrar"]:
        stubbed = {m.name for m in classes[cls].body if isinstance(m, ast.FunctionDef)}
        public = {a for a in dir(getattr(d3former, cls)) if not a.startswith("_")}
        assert public <= stubbed, (cls, public - stubbed)


def test_exports_have_docstrings():
    for name in ["register", "read_cloud", "Registrar", "Registration", "RegistrationError"]:
        assert (getattr(d3former, name).__doc__ or "").strip(), name
    assert "GIL" in d3former.Registrar.__doc__
    assert issubclass(d3former.RegistrationError, RuntimeError)
    assert (Path(d3former.__file__).parent / "py.typed").is_file()
