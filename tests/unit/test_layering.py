"""The package's dependency direction: a module imports only from its own layer or lower ones."""

import ast
from pathlib import Path

import ragstereo

ROOT = Path(ragstereo.__file__).parent
# low to high; see the README's Library section
LAYERS = [["data", "metrics", "checkpoint", "distributed", "timing", "stats", "seeds", "losses", "locks", "depth",
           "results", "tensorboard"],
          ["nn"], ["router"], ["training", "search"], ["models", "presets", "classical", "streaming", "export", "adaptation"], ["api"],
          ["continual"], ["report", "search_plots", "studies", "pretrain"], ["cli"]]
RANK = {name: i for i, group in enumerate(LAYERS) for name in group}


def _part(module: str) -> str:
    return module.split(".")[1]


def test_every_top_level_module_has_a_layer():
    names = {p.stem for p in ROOT.glob("*.py") if p.stem not in ("__init__", "__main__")}
    names |= {p.name for p in ROOT.iterdir() if p.is_dir() and (p / "__init__.py").exists()}
    assert names <= set(RANK), f"give these a layer: {sorted(names - set(RANK))}"


def test_no_module_imports_from_a_higher_layer():
    upward = []
    for path in ROOT.rglob("*.py"):
        parts = path.relative_to(ROOT).with_suffix("").parts
        if parts[0] in ("__init__", "__main__"):
            continue
        me = parts[0]
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module:
                modules = [node.module]
            elif isinstance(node, ast.Import):
                modules = [alias.name for alias in node.names]
            else:
                continue
            for module in modules:
                if module.startswith("ragstereo.") and RANK[_part(module)] > RANK[me]:
                    upward.append(f"{'/'.join(parts)} imports {module}")
    assert not upward, "\n".join(upward)
