"""The package as an editor sees it: stubs for every native name, docstrings from the Rust
docs, and the public names of the issue."""

import ast
import pathlib

import outerloop
from outerloop import _native

STUB = pathlib.Path(outerloop.__file__).with_name("_native.pyi")


def stub_names():
    tree = ast.parse(STUB.read_text())
    names = {}
    for node in tree.body:
        if isinstance(node, (ast.FunctionDef, ast.ClassDef)):
            members = set()
            if isinstance(node, ast.ClassDef):
                members = {n.name for n in node.body if isinstance(n, ast.FunctionDef)}
            names[node.name] = members
        elif isinstance(node, ast.AnnAssign):
            names[node.target.id] = set()
    return names


def test_every_native_name_has_a_stub_and_a_docstring():
    stubs = stub_names()
    public = [n for n in dir(_native) if not n.startswith("_")]
    assert public, "the native module exports nothing"
    for name in public:
        assert name in stubs, f"{name} has no stub in _native.pyi"
        obj = getattr(_native, name)
        if callable(obj) and name != "OuterloopError":
            assert obj.__doc__ and len(obj.__doc__) > 20, f"{name} has no docstring"
        if isinstance(obj, type) and name != "OuterloopError":
            for m in (m for m in vars(obj) if not m.startswith("_")):
                assert m in stubs[name], f"{name}.{m} has no stub"
                assert getattr(obj, m).__doc__, f"{name}.{m} has no docstring"
    assert stubs.keys() - set(public) <= {"__version__"}, stubs.keys() - set(public)


def test_the_public_api_reads_like_the_library():
    for name in outerloop.__all__:
        assert getattr(outerloop, name).__doc__, name
    assert issubclass(outerloop.OuterloopError, ValueError)
    assert outerloop.__version__
