"""Every file the package writes goes through ``core.files``: a write anywhere else must be into a
temporary that ``atomic_path`` or ``staged_directory`` handed out (which is renamed into place, so it
never goes through a planted link). A direct ``path.write_text`` or ``open(path, "w")`` fails here."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from ragstereo.core.files import UnsafePath, atomic_path, checked_target, open_append, write_text

SRC = Path(__file__).resolve().parents[2] / "src" / "ragstereo"
SAFE_CONTEXTS = {"atomic_path", "staged_directory"}
WRITE_METHODS = {"write_text", "write_bytes"}
SAVE_CALLS = {"save", "savefig", "save_file"}


def _name(node: ast.AST) -> str | None:
    if isinstance(node, ast.Call):
        node = node.func
    return node.id if isinstance(node, ast.Name) else node.attr if isinstance(node, ast.Attribute) else None


def _root(node: ast.AST) -> str | None:
    """The leftmost name of a path expression (``tmp / "a" / b`` -> ``tmp``; ``str(tmp)`` -> ``tmp``)."""
    while True:
        if isinstance(node, ast.BinOp):
            node = node.left
        elif isinstance(node, ast.Call) and node.args and _name(node) in {"str", "Path"}:
            node = node.args[0]
        else:
            return node.id if isinstance(node, ast.Name) else None


def _violations(path: Path, label: str | None = None) -> list[str]:
    tree = ast.parse(path.read_text())
    safe = {"os.devnull"}
    for node in ast.walk(tree):  # the temporaries: handed out by atomic_path, staged_directory or mkstemp
        if isinstance(node, ast.With):
            for item in node.items:
                if _name(item.context_expr) in SAFE_CONTEXTS and isinstance(item.optional_vars, ast.Name):
                    safe.add(item.optional_vars.id)
        elif isinstance(node, ast.Assign) and _name(node.value) == "mkstemp" and isinstance(node.targets[0], ast.Tuple):
            safe.add(ast.unparse(node.targets[0].elts[1]))
    for node in ast.walk(tree):  # and files opened on them
        if isinstance(node, ast.With):
            for item in node.items:
                call = item.context_expr
                if (_name(call) == "open" and isinstance(call, ast.Call) and call.args and _root(call.args[0]) in safe
                        and isinstance(item.optional_vars, ast.Name)):
                    safe.add(item.optional_vars.id)
    found = []
    for node in ast.walk(tree):
        if not isinstance(node, ast.Call):
            continue
        name, target = _name(node), None
        if name in WRITE_METHODS and isinstance(node.func, ast.Attribute):
            target = [node.func.value]
        elif name == "open" and isinstance(node.func, ast.Name) and len(node.args) > 1:
            mode = node.args[1]
            if isinstance(mode, ast.Constant) and set(str(mode.value)) & set("wax+"):
                target = [node.args[0]]
        elif name in SAVE_CALLS and node.args:
            target = list(node.args)
        if target is None:
            continue
        if not any(_root(t) in safe or ast.unparse(t) in safe for t in target):
            found.append(f"{label or path.relative_to(SRC)}:{node.lineno}: {ast.unparse(node)[:80]}")
    return found


def test_every_write_goes_through_core_files():
    modules = [p for p in SRC.rglob("*.py") if p.relative_to(SRC).as_posix() != "core/files.py"]
    found = [v for p in modules for v in _violations(p)]
    assert not found, "write through ragstereo.core.files (write_text, open_append, atomic_path):\n" + "\n".join(found)


def test_the_checker_catches_a_direct_write_and_passes_a_staged_one(tmp_path):
    module = tmp_path / "bad.py"
    module.write_text("def f(out):\n    (out / 'a.json').write_text('{}')\n    open(out / 'b', 'a')\n"
                      "    with atomic_path(out / 'c') as tmp:\n        tmp.write_text('ok')\n")
    assert [v.split(":")[1] for v in _violations(module, "bad.py")] == ["2", "3"]


def test_a_planted_link_at_the_target_is_refused(tmp_path):
    victim = tmp_path / "victim.txt"
    victim.write_text("keep")
    out = tmp_path / "out"
    out.mkdir()
    (out / "results.json").symlink_to(victim)
    with pytest.raises(UnsafePath, match="symbolic link"):
        write_text(out / "results.json", "{}")
    with pytest.raises(UnsafePath, match="symbolic link"):
        open_append(out / "results.json")
    assert victim.read_text() == "keep"


def test_a_planted_link_between_the_folder_and_the_target_is_refused(tmp_path):
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    out = tmp_path / "out"
    out.mkdir()
    (out / "scenes").symlink_to(elsewhere, target_is_directory=True)
    with pytest.raises(UnsafePath, match="symbolic link"):
        write_text(out / "scenes" / "0-a.json", "{}", root=out)
    assert list(elsewhere.iterdir()) == []


def test_a_path_outside_the_folder_is_refused(tmp_path):
    out = tmp_path / "out"
    for bad in (tmp_path / "x.json", out / ".." / "x.json", out):
        with pytest.raises(UnsafePath):
            checked_target(bad, out)
    assert not out.exists() and not (tmp_path / "x.json").exists()


def test_writes_land_whole_with_the_umask_mode_and_append(tmp_path):
    out = tmp_path / "out"
    write_text(out / "sub" / "a.txt", "one\n", root=out)
    with open_append(out / "sub" / "a.txt", root=out) as fh:
        fh.write("two\n")
    assert (out / "sub" / "a.txt").read_text() == "one\ntwo\n"
    with pytest.raises(RuntimeError):
        with atomic_path(out / "b.txt") as tmp:
            tmp.write_text("half")
            raise RuntimeError("killed")
    assert sorted(p.name for p in out.iterdir()) == ["sub"]
