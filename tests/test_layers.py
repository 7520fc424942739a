"""The layer rule of docs/architecture.md, checked on the source: every import of a jaxcab
module (module level and inside functions, relative imports resolved) runs down or within a
layer, no chain of imports comes back to where it started, and few imports hide inside
functions. Plus start-up: ``import jaxcab`` loads none of the heavy optional packages, and
every lazily exported name resolves."""

from __future__ import annotations

import ast
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "jaxcab"
FACADE = "jaxcab"  # the package's __init__: the lazy door above all layers

# Edges that start inside jaxcab/fit/ and break the rule today: the fit layer is being
# restructured on another branch (issue 16). Delete entries as they are fixed; the test fails
# on an entry that no longer exists, so this list can only shrink. Nothing outside fit/ may
# be added here.

# Caps on imports of jaxcab modules made inside functions (lazy loading of heavy layers in the
# command line, report and plots is what they are for; dodging loops is not). Lower them when
# you remove some; the test prints the list.
MAX_FUNCTION_LEVEL = 46  # outside jaxcab/fit/ (cli, campaign.cli, io.coolest: lazy by design)
MAX_FUNCTION_LEVEL_FIT = 2     # inside jaxcab/fit/

HEAVY = ("blackjax", "numpyro", "dask", "distributed", "arviz", "coolest", "matplotlib",
         "optax")


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


MODULES: dict[str, Path] = {_module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def read_layers() -> list[tuple[str, tuple[str, ...]]]:
    """``[(layer, module prefixes)]`` bottom first, from the table in docs/architecture.md."""
    text = (ROOT / "docs" / "architecture.md").read_text()
    block = re.search(r"<!-- layer table[^>]*-->\s*```text\n(.*?)```", text, re.S)
    assert block, "docs/architecture.md has no layer table"
    rows = [line.split() for line in block.group(1).splitlines() if line.strip()]
    return [(row[0], tuple(row[1:])) for row in reversed(rows)]


LAYERS = read_layers()


def layer_of(module: str) -> int | None:
    """Index of the layer of ``module`` (0 = bottom): the longest matching prefix."""
    best, best_len = None, -1
    for i, (_, prefixes) in enumerate(LAYERS):
        for p in prefixes:
            if (module == p or module.startswith(p + ".")) and len(p) > best_len:
                best, best_len = i, len(p)
    return best


def _resolve(name: str) -> str:
    """The module a dotted import name loads last: the name itself or its longest module
    prefix (``jaxcab.mocks.Mock`` -> ``jaxcab.mocks``)."""
    while name not in MODULES and "." in name:
        name = name.rpartition(".")[0]
    return name


def imports_of(module: str) -> list[tuple[str, int, bool]]:
    """``[(target module, line, inside a function)]`` of every jaxcab import of ``module``."""
    path = MODULES[module]
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    out = []

    def visit(node, in_function: bool) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.Import):
                out.extend((_resolve(a.name), child.lineno, in_function) for a in child.names
                           if a.name.split(".")[0] == "jaxcab")
            elif isinstance(child, ast.ImportFrom):
                if child.level:
                    base = package.split(".")[: len(package.split(".")) - child.level + 1]
                    source = ".".join(base + ([child.module] if child.module else []))
                else:
                    source = child.module or ""
                if source.split(".")[0] == "jaxcab":
                    for a in child.names:
                        sub = f"{source}.{a.name}"
                        out.append((sub if sub in MODULES else _resolve(source), child.lineno,
                                    in_function))
            visit(child, in_function or isinstance(
                child, ast.FunctionDef | ast.AsyncFunctionDef | ast.Lambda))

    visit(ast.parse(path.read_text(), str(path)), False)
    return out


EDGES: dict[tuple[str, str], list[tuple[int, bool]]] = {}
for _m in MODULES:
    for _target, _line, _in_fn in imports_of(_m):
        if _target != _m:
            EDGES.setdefault((_m, _target), []).append((_line, _in_fn))


def _where(edge) -> str:
    src, dst = edge
    lines = ", ".join(f"{ln}{' (in a function)' if fn else ''}" for ln, fn in EDGES[edge])
    return f"{src} -> {dst}  ({MODULES[src].relative_to(ROOT)}:{lines})"


def _checked_edges() -> list[tuple[str, str]]:
    return list(EDGES)


def test_every_module_has_a_layer():
    missing = [m for m in MODULES if m != FACADE and layer_of(m) is None]
    assert not missing, ("modules with no layer in docs/architecture.md: " + ", ".join(missing))
    named = {p for _, prefixes in LAYERS for p in prefixes}
    assert not named - set(MODULES), f"the table names no such modules: {named - set(MODULES)}"


def test_no_import_runs_up_a_layer():
    # the facade is above every layer: it may import any module, none may import it
    up = [e for e in _checked_edges() if e[0] != FACADE
          and (e[1] == FACADE or layer_of(e[1]) > layer_of(e[0]))]
    report = "\n".join(
        f"  [{LAYERS[layer_of(s)][0]} -> "
        f"{'facade' if d == FACADE else LAYERS[layer_of(d)][0]}] {_where((s, d))}"
        for s, d in sorted(up))
    assert not up, f"{len(up)} import(s) run up a layer:\n{report}"


def _cycles(edges) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan, iterative)."""
    graph: dict[str, list[str]] = {}
    for s, d in edges:
        graph.setdefault(s, []).append(d)
        graph.setdefault(d, [])
    index, low, on_stack, stack, comps = {}, {}, set(), [], []
    counter = 0
    for root in graph:
        if root in index:
            continue
        work = [(root, iter(graph[root]))]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on_stack.add(root)
        while work:
            node, children = work[-1]
            for child in children:
                if child not in index:
                    index[child] = low[child] = counter
                    counter += 1
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(graph[child])))
                    break
                if child in on_stack:
                    low[node] = min(low[node], index[child])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[node])
                if low[node] == index[node]:
                    comp = []
                    while True:
                        top = stack.pop()
                        on_stack.discard(top)
                        comp.append(top)
                        if top == node:
                            break
                    if len(comp) > 1:
                        comps.append(sorted(comp))
    return comps


def test_cycle_finder_finds_loops():
    assert _cycles([("a", "b"), ("b", "c"), ("c", "a"), ("c", "d")]) == [["a", "b", "c"]]
    assert _cycles([("a", "b"), ("b", "c"), ("a", "c")]) == []


def test_no_import_loops():
    edges = _checked_edges()
    loops = _cycles(edges)
    report = []
    for comp in loops:
        members = set(comp)
        report.append("  loop through " + ", ".join(comp) + ":")
        report += [f"    {_where(e)}" for e in sorted(edges) if {*e} <= members]
    assert not loops, f"{len(loops)} import loop(s):\n" + "\n".join(report)


def test_function_level_imports_are_capped():
    # one count per import statement (``from a import b, c`` inside a function counts once)
    inner = sorted({(s, ln): d for (s, d), uses in EDGES.items() for ln, fn in uses
                    if fn}.items())
    outside = [e for e in inner if not e[0][0].startswith("jaxcab.fit")]
    in_fit = [e for e in inner if e[0][0].startswith("jaxcab.fit")]
    listing = "\n".join(f"  {s}:{ln} -> {d}" for (s, ln), d in inner)
    print(f"function-level imports of jaxcab modules: {len(outside)} outside fit/, "
          f"{len(in_fit)} in fit/\n{listing}")
    assert len(outside) <= MAX_FUNCTION_LEVEL, (
        f"{len(outside)} function-level imports outside fit/ (cap {MAX_FUNCTION_LEVEL}):\n"
        + listing)
    assert len(in_fit) <= MAX_FUNCTION_LEVEL_FIT, (
        f"{len(in_fit)} function-level imports in fit/ (cap {MAX_FUNCTION_LEVEL_FIT}):\n"
        + listing)


def _run(code: str) -> str:
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=ROOT, timeout=300, check=False)
    assert out.returncode == 0, out.stderr
    return out.stdout


def test_import_jaxcab_loads_no_heavy_package():
    code = ("import jaxcab, sys; print(sorted(m for m in sys.modules "
            f"if m.split('.')[0] in {set(HEAVY)!r}))")
    assert _run(code).strip() == "[]"


def test_command_line_checks_arguments_before_heavy_imports(tmp_path):
    code = ("import contextlib, io, sys; from jaxcab.cli import main\n"
            "with contextlib.redirect_stdout(io.StringIO()):\n"
            "    try: main(['--help'])\n"
            "    except SystemExit: pass\n"
            f"rc = main(['report', {str(tmp_path / 'nonexistent_dir')!r}])\n"
            "print(rc, sorted({m.split('.')[0] for m in sys.modules} & "
            f"{{'jax', *{HEAVY!r}}}))")
    rc, loaded = _run(code).strip().split(" ", 1)
    assert rc == "2" and loaded == "[]"


def test_import_jaxcab_switches_on_float64():
    # jaxcab first: jax reads JAX_ENABLE_X64 when it is imported
    code = "import jaxcab, jax.numpy as jnp; print(jnp.ones(2).dtype, jnp.arange(2).dtype)"
    assert _run(code).split() == ["float64", "int64"]


def test_enable_float64_when_jax_is_imported(monkeypatch):
    import jax

    from jaxcab._runtime import enable_float64

    monkeypatch.delenv("JAX_ENABLE_X64", raising=False)
    jax.config.update("jax_enable_x64", False)
    try:
        enable_float64()
        assert jax.config.jax_enable_x64 and jax.numpy.ones(1).dtype == "float64"
    finally:
        jax.config.update("jax_enable_x64", True)


def test_every_public_name_resolves():
    import jaxcab
    import jaxcab.campaign
    import jaxcab.plots

    for package in (jaxcab, jaxcab.campaign, jaxcab.plots):
        unresolved = [n for n in package.__all__ if getattr(package, n, None) is None]
        assert not unresolved, f"{package.__name__}: {unresolved}"
    assert jaxcab.fit_cab is jaxcab.fit.fit_cab and jaxcab.EPL.__name__ == "EPL"


def test_public_names_point_at_existing_modules():
    import jaxcab
    import jaxcab.campaign
    import jaxcab.plots

    for table in (jaxcab._EXPORTS, jaxcab.campaign._EXPORTS, jaxcab.plots._EXPORTS):
        missing = sorted({m for m in table.values() if m not in MODULES})
        assert not missing, f"lazy exports name modules that do not exist: {missing}"
    for package in (jaxcab.campaign, jaxcab.plots):  # string imports hide no upward edge
        up = {m for m in package._EXPORTS.values()
              if layer_of(m) != layer_of(package.__name__)}
        assert not up, f"{package.__name__} lazily exports from other layers: {up}"
    assert set(jaxcab.__all__) <= set(dir(jaxcab))
    assert not {m for m in jaxcab._SUBMODULES if f"jaxcab.{m}" not in MODULES}
    with pytest.raises(AttributeError, match="no attribute 'nonexistent'"):
        jaxcab.nonexistent  # noqa: B018
