"""The fit layer's imports (parsed, not run): no loops between the modules of jaxcab/fit, and
nothing imported from the layers above it (report, cli, demo, campaign, plots, io except
io.npz) or outside the layers below it."""

import ast
from pathlib import Path

FIT = Path(__file__).resolve().parents[1] / "jaxcab" / "fit"
BELOW = ("jaxcab._checks", "jaxcab.stats", "jaxcab.cosmology", "jaxcab.mass", "jaxcab.lensing",
         "jaxcab.solve", "jaxcab.imaging", "jaxcab.light", "jaxcab.likelihood",
         "jaxcab.mocks", "jaxcab.observation", "jaxcab.io.npz")


def _imports(path: Path) -> list[tuple[str, bool]]:
    """``(module, at module level)`` of every jaxcab import in ``path``."""
    tree = ast.parse(path.read_text())
    top = {id(n) for n in tree.body}
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module]
            if node.module == "jaxcab.fit":  # from jaxcab.fit import fisher
                names = [f"jaxcab.fit.{a.name}" for a in node.names]
        elif isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        else:
            continue
        out += [(n, id(node) in top) for n in names if n.split(".")[0] == "jaxcab"]
    return out


def _graph() -> dict[str, set[str]]:
    mods = {f"jaxcab.fit.{p.stem}": p for p in FIT.glob("*.py") if p.stem != "__init__"}
    return {m: {n for n, _ in _imports(p) if n in mods} for m, p in mods.items()}


def test_fit_imports_only_the_layers_below():
    bad = [(p.name, n) for p in FIT.glob("*.py") for n, _ in _imports(p)
           if not n.startswith("jaxcab.fit") and not n.startswith(BELOW)]
    assert not bad, bad


def test_no_import_loops_inside_fit():
    graph = _graph()
    state: dict[str, int] = {}
    loops = []

    def visit(m, stack):
        state[m] = 1
        for n in sorted(graph[m]):
            if state.get(n) == 1:
                loops.append(stack[stack.index(n):] + [n])
            elif n not in state:
                visit(n, stack + [n])
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m, [m])
    assert not loops, loops
