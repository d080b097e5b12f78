"""The package's dependency direction: each folder is a layer, and a module imports only from its own
layer or lower ones; no module grows past 400 lines."""

import ast
from pathlib import Path

import ragstereo

ROOT = Path(ragstereo.__file__).parent
# low to high (docs/design.md, "Layers")
LAYERS = ["core", "tasks", "data", "nn", "router", "train", "search", "inference", "continual", "analysis", "cli"]
RANK = {name: i for i, name in enumerate(LAYERS)}


def _modules():
    for path in ROOT.rglob("*.py"):
        parts = path.relative_to(ROOT).with_suffix("").parts
        if parts[0] not in ("__init__", "__main__"):
            yield path, parts


def test_every_module_sits_in_a_layer_folder():
    flat = sorted("/".join(parts) for _, parts in _modules() if len(parts) == 1)
    assert not flat, f"give these a folder: {flat}"
    folders = {p.name for p in ROOT.iterdir() if p.is_dir() and (p / "__init__.py").exists()}
    assert folders <= set(RANK), f"give these folders a layer: {sorted(folders - set(RANK))}"


def test_no_module_imports_from_a_higher_layer():
    upward = []
    for path, parts in _modules():
        me = parts[0]
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module:
                modules = [node.module] if node.module != "ragstereo" else [f"ragstereo.{a.name}" for a in node.names]
            elif isinstance(node, ast.Import):
                modules = [alias.name for alias in node.names]
            else:
                continue
            for module in modules:
                if module.startswith("ragstereo.") and RANK.get(module.split(".")[1], -1) > RANK[me]:
                    upward.append(f"{'/'.join(parts)} imports {module}")
    assert not upward, "\n".join(upward)


def test_no_module_is_over_400_lines():
    long = {"/".join(parts): n for path, parts in _modules() if (n := len(path.read_text().splitlines())) > 400}
    assert not long, f"split these: {long}"
