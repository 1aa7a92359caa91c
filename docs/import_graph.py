"""The package's import graph: its rooms, its arrows, and the picture in docs/architecture.md.

Usage (from the repository root; ``make import-graph`` does both)::

    python docs/import_graph.py            # print the rooms, the arrows between them, cycles
    python docs/import_graph.py --write    # also rewrite docs/import_graph.txt and .png

Every ``import`` statement of every module of ``auv_nacfb/`` counts, the ones inside
functions (lazy imports) too. ``import a.b.c`` and ``from a.b import c`` (c a module) are an
arrow to ``a.b.c``; ``from a.b import name`` (name not a module) is an arrow to ``a.b``
(its ``__init__``). ``test/test_architecture.py`` checks that ``docs/import_graph.txt`` is
this graph (so the picture is regenerated with the code) and that it has no cycle.
"""

from __future__ import annotations

import argparse
import ast
import sys
from collections.abc import Iterable, Mapping
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = 'auv_nacfb'
EDGES_FILE = ROOT / 'docs' / 'import_graph.txt'
PICTURE_FILE = ROOT / 'docs' / 'import_graph.png'

#: Rooms, from the bottom (mathematics) to the top (orchestrators): a module belongs to the
#: first room whose prefix it starts with. Arrows should point down or sideways.
ROOMS = (
    ('core', ('auv_nacfb.core',)),
    ('data', ('auv_nacfb.config', 'auv_nacfb.contract', 'auv_nacfb.provenance',
              'auv_nacfb.locate', 'auv_nacfb')),
    ('bag', ('auv_nacfb.bag', 'auv_nacfb.plots')),
    ('ros', ('auv_nacfb.ros', 'auv_nacfb.launch')),
    ('orchestrators', ('auv_nacfb.experiment', 'auv_nacfb.sweep', 'auv_nacfb.sweep_report',
                       'auv_nacfb.bench',
                       'auv_nacfb.bench_loop', 'auv_nacfb.bench_realtime',
                       'auv_nacfb.bench_pingpong', 'auv_nacfb.bench_chain',
                       'auv_nacfb.ablation', 'auv_nacfb.remus_report', 'auv_nacfb.noise_study',
                       'auv_nacfb.suite', 'auv_nacfb.tune', 'auv_nacfb.benchmark',
                       'auv_nacfb.cli')),
)


def module_name(path: Path, root: Path = ROOT) -> str:
    """Name ``auv_nacfb/core/paths.py`` ``auv_nacfb.core.paths`` (a package: its own name)."""
    parts = list(path.relative_to(root).with_suffix('').parts)
    if parts[-1] == '__init__':
        parts.pop()
    return '.'.join(parts)


def modules(root: Path = ROOT) -> dict[str, Path]:
    """Every module of the package, by name."""
    return {module_name(path, root): path for path in sorted((root / PACKAGE).rglob('*.py'))}


def _resolve(node: ast.ImportFrom, name: str, is_package: bool) -> str:
    if node.level == 0:
        return node.module or ''
    base = name.split('.') if is_package else name.split('.')[:-1]
    base = base[:len(base) - (node.level - 1)]
    return '.'.join([*base, node.module] if node.module else base)


def imports_of(name: str, path: Path, known: Mapping[str, Path]) -> set[str]:
    """Return the package modules that module ``name`` imports (anywhere in its body)."""
    found: set[str] = set()
    is_package = path.name == '__init__.py'
    for node in ast.walk(ast.parse(path.read_text(encoding='utf-8'), filename=str(path))):
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = _resolve(node, name, is_package)
            targets = [f'{base}.{alias.name}' if f'{base}.{alias.name}' in known else base
                       for alias in node.names]
        else:
            continue
        for target in targets:
            while target and target not in known:   # 'a.b.c' of a package a.b: a.b
                target = target.rpartition('.')[0]
            if target and target != name:
                found.add(target)
    return found


def import_graph(root: Path = ROOT) -> dict[str, set[str]]:
    """Return module -> the package modules it imports."""
    known = modules(root)
    return {name: imports_of(name, path, known) for name, path in known.items()}


def room_of(module: str) -> str:
    """Return the room of a module (see :data:`ROOMS`)."""
    for room, prefixes in ROOMS:
        if any(module == p or module.startswith(p + '.') for p in prefixes if p != PACKAGE):
            return room
    return 'data'


def cycles(graph: Mapping[str, Iterable[str]]) -> list[list[str]]:
    """Return the strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(node: str) -> None:
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for nxt in sorted(graph.get(node, ())):
            if nxt not in index:
                visit(nxt)
                low[node] = min(low[node], low[nxt])
            elif nxt in on_stack:
                low[node] = min(low[node], index[nxt])
        if low[node] == index[node]:
            component = []
            while True:
                member = stack.pop()
                on_stack.discard(member)
                component.append(member)
                if member == node:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    sys.setrecursionlimit(max(1000, 10 * len(graph)))
    for node in sorted(graph):
        if node not in index:
            visit(node)
    return sorted(found)


def edge_lines(graph: Mapping[str, Iterable[str]]) -> list[str]:
    """Return ``a -> b`` per arrow, sorted: the content of docs/import_graph.txt."""
    return [f'{a} -> {b}' for a in sorted(graph) for b in sorted(graph[a])]


def room_arrows(graph: Mapping[str, Iterable[str]]) -> dict[tuple[str, str], int]:
    """Return (from room, to room) -> number of module arrows between different rooms."""
    counts: dict[tuple[str, str], int] = {}
    for a, targets in graph.items():
        for b in targets:
            if room_of(a) != room_of(b):
                key = (room_of(a), room_of(b))
                counts[key] = counts.get(key, 0) + 1
    return dict(sorted(counts.items()))


def upward_arrows(graph: Mapping[str, Iterable[str]]) -> list[str]:
    """Return the arrows from a lower room to a higher one (there should be none)."""
    order = {room: k for k, (room, _) in enumerate(ROOMS)}
    return [f'{a} -> {b}' for a in sorted(graph) for b in sorted(graph[a])
            if order[room_of(b)] > order[room_of(a)]]


def draw(graph: Mapping[str, Iterable[str]], out: Path) -> None:
    """Draw the modules in their rooms (columns, bottom room left) and every arrow."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    rooms = [room for room, _ in ROOMS]
    members = {room: sorted(m for m in graph if room_of(m) == room) for room in rooms}
    tallest = max(len(m) for m in members.values())
    where = {}
    for col, room in enumerate(rooms):
        for row, module in enumerate(members[room]):
            where[module] = (col * 3.2, tallest - row * tallest / max(len(members[room]), 1))
    fig, ax = plt.subplots(figsize=(18, 0.32 * tallest + 2))
    for a, targets in graph.items():
        for b in targets:
            (x0, y0), (x1, y1) = where[a], where[b]
            colour = '#c0392b' if rooms.index(room_of(b)) > rooms.index(room_of(a)) else (
                '#9aa5b1' if room_of(a) != room_of(b) else '#d5dbe1')
            ax.annotate('', xy=(x1, y1), xytext=(x0, y0),
                        arrowprops=dict(arrowstyle='->', color=colour, lw=0.6,
                                        shrinkA=4, shrinkB=4))
    for module, (x, y) in where.items():
        ax.text(x, y, module.removeprefix(PACKAGE + '.'), fontsize=7, ha='center',
                va='center', bbox=dict(boxstyle='round,pad=0.2', fc='white', ec='#34495e',
                                       lw=0.5))
    for col, room in enumerate(rooms):
        ax.text(col * 3.2, tallest + 1.2, room, fontsize=11, ha='center', weight='bold')
    ax.set_xlim(-1.6, (len(rooms) - 1) * 3.2 + 1.6)
    ax.set_ylim(-0.5, tallest + 2)
    ax.axis('off')
    ax.set_title('auv_nacfb imports: arrows point from the importer to the imported module '
                 '(grey between rooms; red would be an arrow up)', fontsize=10)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    """Print the graph summary; with ``--write`` regenerate the edge list and the picture."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--write', action='store_true',
                        help='rewrite docs/import_graph.txt and docs/import_graph.png')
    args = parser.parse_args(argv)
    graph = import_graph()
    print(f'{len(graph)} modules, {sum(len(v) for v in graph.values())} import arrows')
    for room, _ in ROOMS:
        names = sorted(m for m in graph if room_of(m) == room)
        print(f'  {room:14s} {len(names):3d} modules')
    print('arrows between rooms (from -> to: count):')
    for (a, b), count in room_arrows(graph).items():
        print(f'  {a:14s} -> {b:14s} {count:3d}')
    up, loops = upward_arrows(graph), cycles(graph)
    print('arrows up: ' + ('none' if not up else ', '.join(up)))
    print('import cycles: ' + ('none' if not loops else '; '.join(' <-> '.join(c)
                                                                  for c in loops)))
    if args.write:
        EDGES_FILE.write_text('# generated by docs/import_graph.py --write; do not edit\n'
                              + '\n'.join(edge_lines(graph)) + '\n', encoding='utf-8')
        draw(graph, PICTURE_FILE)
        print(f'wrote {EDGES_FILE.relative_to(ROOT)} and {PICTURE_FILE.relative_to(ROOT)}')
    return 1 if up or loops else 0


if __name__ == '__main__':
    sys.exit(main())
