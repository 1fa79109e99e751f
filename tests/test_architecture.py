"""The layers stay layers (docs/architecture.md): no import loop between modules (imports
inside functions count), core/ never imports bpy nor the Blender or CLI layers, the
extension never imports the generators, no function in core/section/ is over 80 lines,
and no comment carries an issue number."""
import ast
import os
import re

from xs_testutil import ROOT

PACKAGE = os.path.join(ROOT, "xsection_addon")
MAX_SECTION_FUNCTION_LINES = 80


def _modules():
    """module name -> (path, parsed tree) of every module of xsection_addon."""
    out = {}
    for dirpath, _, names in os.walk(PACKAGE):
        for n in names:
            if n.endswith(".py"):
                path = os.path.join(dirpath, n)
                rel = os.path.relpath(path, ROOT)[:-3].split(os.sep)
                if rel[-1] == "__init__":
                    rel = rel[:-1]
                with open(path, encoding="utf-8") as fh:
                    out[".".join(rel)] = (path, ast.parse(fh.read()))
    return out


def _imports(name, path, tree):
    """Every module name an import statement of the module names (absolute)."""
    pkg = name.split(".") if path.endswith("__init__.py") else name.split(".")[:-1]
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield a.name
        elif isinstance(node, ast.ImportFrom):
            base = ".".join(pkg[:len(pkg) - node.level + 1] + ([node.module] if node.module else [])) \
                if node.level else node.module
            yield base
            for a in node.names:
                yield f"{base}.{a.name}"


def _graph():
    mods = _modules()
    graph = {}
    for name, (path, tree) in mods.items():
        graph[name] = {t for t in _imports(name, path, tree)
                       if t in mods and t != name and not name.startswith(t + ".")}
    return mods, graph


def _loops(graph):
    """Strongly connected components of more than one module (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))
    for v in graph:
        if v not in index:
            visit(v)
    return out


def test_no_import_loop():
    _, graph = _graph()
    assert _loops(graph) == []


def test_core_depends_on_no_outer_layer():
    mods, _ = _graph()
    for name, (path, tree) in mods.items():
        targets = set(_imports(name, path, tree))
        if name.startswith("xsection_addon.core"):
            bad = {t for t in targets if t.split(".")[0] == "bpy" or t.startswith("xsection_addon.blender")
                   or t.startswith("xsection_addon.cli") or t.startswith("xsection_synth")}
            assert not bad, (name, bad)
        # the extension ships without the generators: only the CLI's sample/demo name them (lazily)
        if name != "xsection_addon.cli.samples":
            assert not any(t.startswith("xsection_synth") for t in targets), name
        # nor the fuzzer: it drives the command line from outside
        assert not any(t.startswith("xsection_fuzz") for t in targets), name


def test_no_long_function_in_the_section_stages():
    mods, _ = _graph()
    long = []
    for name, (path, tree) in mods.items():
        if not name.startswith("xsection_addon.core.section"):
            continue
        for node in ast.walk(tree):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                n = node.end_lineno - node.lineno + 1
                if n > MAX_SECTION_FUNCTION_LINES:
                    long.append((name, node.name, n))
    assert long == []


def test_no_issue_numbers_in_the_code():
    hits = []
    for name, (path, _) in _modules().items():
        with open(path, encoding="utf-8") as fh:
            for i, line in enumerate(fh, 1):
                if re.search(r"#.*\bissue\s*#?\d", line, re.I):
                    hits.append(f"{path}:{i}")
    assert hits == []
