"""The package's shape (DESIGN.md): arrows point one way, cli -> jobs ->
planners / evaluation / simulate -> core -> kernels, with no import cycle and no
oversized module. Imports inside functions count too."""

from __future__ import annotations

import ast
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src" / "fisherview"

#: the pure math core: no I/O modules, no orchestration
CORE = {"terrain", "camera", "information", "utilities", "nbv", "vehicle", "safety", "errors", "budget", "config",
        "_config_base", "_config_jobs", "_config_tour", "_config_planners", "multirotor", "plausibility", "requirement", "matching",
        "_matching_kernels", "stats"}
#: what only the command line and the jobs may import
TOP = {"cli", "cli_tour", "jobs", "demo", "report"}


def _modules():
    for p in sorted(SRC.rglob("*.py")):
        rel = p.relative_to(SRC).with_suffix("")
        parts = list(rel.parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        yield ".".join(parts), p


def _imports(name: str, path: Path) -> set[str]:
    """fisherview-internal modules imported anywhere in the file (dotted, relative to the package)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    is_pkg = path.name == "__init__.py"
    base = name.split(".") if is_pkg else name.split(".")[:-1]
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                anchor = base[:len(base) - (node.level - 1)] if node.level > 1 else base
                mod = anchor + (node.module.split(".") if node.module else [])
            elif node.module and node.module.startswith("fisherview"):
                mod = node.module.split(".")[1:]
            else:
                continue
            targets = [mod + [a.name] for a in node.names] if not node.module or node.level else [mod]
            for t in targets:
                out.add(".".join(t))
            out.add(".".join(mod))
        elif isinstance(node, ast.Import):
            for a in node.names:
                if a.name.startswith("fisherview."):
                    out.add(a.name.split(".", 1)[1])
    known = {n for n, _ in _modules()}
    resolved = set()
    for m in out:
        while m and m not in known:
            m = m.rpartition(".")[0]
        if m and m != name:
            resolved.add(m)
    return resolved


def _graph():
    return {name: _imports(name, path) for name, path in _modules() if name}


def _top(name: str) -> str:
    return name.split(".")[0]


def test_the_import_graph_sees_relative_absolute_and_local_imports():
    g = _graph()
    assert "kernels" in g["information"] and "kernels._walk" in g["kernels._map"]
    assert "utilities" in g["planners.active"]
    assert any(d.startswith("jobs") for d in g["cli"])  # imported inside functions


def test_no_import_cycles():
    g = _graph()
    # package __init__ files re-export their children: an edge parent -> child is not a cycle
    g = {n: {m for m in deps if not m.startswith(n + ".")} for n, deps in g.items()}
    index, low, stack, on, comps = {}, {}, [], set(), []

    def visit(v, counter=[0]):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in g.get(v, ()):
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
                comps.append(sorted(comp))

    for v in list(g):
        if v not in index:
            visit(v)
    assert not comps, f"import cycles: {comps}"


def test_layers_point_one_way():
    g = _graph()
    bad = []
    for name, deps in g.items():
        top = _top(name)
        for d in deps:
            dt = _top(d)
            if top == "kernels" and dt != "kernels":
                bad.append((name, d))                 # kernels import nothing of ours
            elif top in CORE and dt not in CORE | {"kernels"}:
                bad.append((name, d))                 # the core has no I/O and no orchestration
            elif top not in TOP and dt in TOP:
                bad.append((name, d))                 # only cli / jobs call jobs
    assert not bad, f"imports against the layering: {bad}"


def test_no_oversized_modules():
    big = {str(p.relative_to(SRC)): n for _, p in _modules()
           if (n := len(p.read_text(encoding="utf-8").splitlines())) > 500}
    assert not big, f"modules over 500 lines: {big}"


def test_kernel_cache_is_dropped_when_any_kernel_source_changes(tmp_path):
    """Numba keys a cached kernel on its own file only but compiles its callees into it;
    the package drops all its cached kernels, in every sub-package, when any source that
    defines kernels changes (a helper called from another module or sub-package), and
    keeps them when a file without kernels changes."""
    from fisherview.kernels._cache import invalidate_stale_cache, kernel_sources
    (tmp_path / "kernels").mkdir()
    (tmp_path / "_a.py").write_text("@nb.njit(cache=True)\ndef f(): return 1\n")
    (tmp_path / "kernels" / "_b.py").write_text("@nb.njit(cache=True)\ndef g(): return 1\n")
    (tmp_path / "cli.py").write_text("print('no kernels here')\n")
    assert [p.name for p in kernel_sources(tmp_path)] == ["_a.py", "_b.py"]
    cache, sub = tmp_path / "__pycache__", tmp_path / "kernels" / "__pycache__"
    cache.mkdir()
    sub.mkdir()
    (cache / "_a.f-1.py311.nbi").write_text("stale")
    assert invalidate_stale_cache(tmp_path)            # first sight: no stamp, drop
    assert not (cache / "_a.f-1.py311.nbi").exists()
    (cache / "_a.f-1.py311.nbc").write_text("fresh")
    (sub / "_b.g-1.py311.nbc").write_text("fresh")
    assert not invalidate_stale_cache(tmp_path)        # unchanged sources keep the cache
    (tmp_path / "cli.py").write_text("print('changed, still no kernels')\n")
    assert not invalidate_stale_cache(tmp_path)        # a file without kernels: kept
    assert (cache / "_a.f-1.py311.nbc").exists() and (sub / "_b.g-1.py311.nbc").exists()
    (tmp_path / "kernels" / "_b.py").write_text("@nb.njit(cache=True)\ndef g(): return 2\n")   # a callee changed
    assert invalidate_stale_cache(tmp_path)
    assert not (cache / "_a.f-1.py311.nbc").exists() and not (sub / "_b.g-1.py311.nbc").exists()
