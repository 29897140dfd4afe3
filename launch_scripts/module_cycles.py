#!/usr/bin/env python3
"""Finds cycles between the modules of every crate of the workspace; exit status 1 if there is one.

A crate is a target of a workspace member (its library, each binary, test, example and bench, as
Cargo.toml declares them or Cargo finds them). A module is a file (`foo.rs`) or a folder
(`foo/mod.rs`, or `foo.rs` beside a `foo/` folder), found from the crate root through its
`mod foo;` declarations; an inline `mod tests { ... }` belongs to its file. Module A uses module B
when A's file names a path into B: `use crate::b::...`, `crate::b::x` in code, `super::`/`self::`
paths, and paths through a child module it declares (`node::run`). A `pub use` re-export is not a
use of its own: a path through it counts toward the module that defines the item.

Submodules count toward their top-level module (level 1: `sim::plant` is `sim`), and again at
each deeper level (level 2: `sim::plant` itself). At every level, each strongly connected set of
modules is printed with its shortest cycles and, for each step of a cycle, the line that makes it.

The code of a module's unit tests (`#[cfg(test)] mod tests`) counts: a test that reaches up
from a low module is a use like any other.

Usage: module_cycles.py [--crate NAME] [--edges] [--no-tests]
  --crate NAME  only the crates whose package or target is NAME
  --edges       also print every use between modules
  --no-tests    leave out the uses in #[cfg(test)] modules
"""

import argparse
import re
import sys
import tomllib
from collections import defaultdict, deque
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
IDENT = r"[A-Za-z_][A-Za-z0-9_]*"


RAW = re.compile(r'b?r(#*)"')
CHAR = re.compile(r"'(\\(u\{[0-9a-fA-F]+\}|x[0-9a-fA-F]{2}|.)|[^\\'])'", re.S)


def strip(text):
    """The text with comments, string and char literals blanked (newlines kept, so lines count)."""
    out = []
    i, n = 0, len(text)

    def blank(s):
        return "".join(c if c == "\n" else " " for c in s)

    while i < n:
        c = text[i]
        if text.startswith("//", i):
            j = text.find("\n", i)
            j = n if j < 0 else j
            out.append(blank(text[i:j]))
            i = j
        elif text.startswith("/*", i):
            depth, j = 1, i + 2
            while j < n and depth:
                if text.startswith("/*", j):
                    depth, j = depth + 1, j + 2
                elif text.startswith("*/", j):
                    depth, j = depth - 1, j + 2
                else:
                    j += 1
            out.append(blank(text[i:j]))
            i = j
        elif (m := RAW.match(text, i)) and (i == 0 or not re.match(r"\w", text[i - 1])):
            end = '"' + m.group(1)
            j = text.find(end, m.end())
            j = n if j < 0 else j + len(end)
            out.append(blank(text[i:j]))
            i = j
        elif c == '"' or (c == "b" and text.startswith('b"', i) and (i == 0 or not re.match(r"\w", text[i - 1]))):
            j = i + (2 if c == "b" else 1)
            while j < n and text[j] != '"':
                j += 2 if text[j] == "\\" else 1
            out.append(blank(text[i : j + 1]))
            i = j + 1
        elif c == "'":
            # A char literal ('x', '\n', '\u{1F600}'), else a lifetime or a label.
            m = CHAR.match(text, i)
            if m:
                out.append(blank(m.group(0)))
                i = m.end()
            else:
                out.append(c)
                i += 1
        else:
            out.append(c)
            i += 1
    return "".join(out)


def parse_use_tree(tree):
    """The paths of a use tree (`a::{b, c::{d as e, self}}` -> [a::b, a::c::d, a::c]), as lists."""
    tree = re.sub(r"\s+as\s+" + IDENT, "", tree)
    tree = re.sub(r"\s+", "", tree)
    paths = []

    def walk(prefix, s):
        # Split s at top-level commas.
        parts, depth, cur = [], 0, ""
        for ch in s:
            if ch == "{":
                depth += 1
            elif ch == "}":
                depth -= 1
            if ch == "," and depth == 0:
                parts.append(cur)
                cur = ""
            else:
                cur += ch
        if cur:
            parts.append(cur)
        for p in parts:
            if "{" in p:
                head, _, rest = p.partition("{")
                head = [x for x in head.split("::") if x]
                walk(prefix + head, rest[: rest.rfind("}")])
            else:
                segs = [x for x in p.split("::") if x]
                segs = [x for x in segs if x != "*"]
                if segs and segs[-1] == "self":
                    segs = segs[:-1]
                paths.append(prefix + segs)

    walk([], tree)
    return paths


USE = re.compile(r"(?P<vis>\bpub\s*(\([^)]*\))?\s*)?\buse\s+(?P<tree>[^;]+);")
MOD_DECL = re.compile(r"(?P<attrs>(#\[[^\]]*\]\s*)*)(pub\s*(\([^)]*\))?\s*)?\bmod\s+(?P<name>" + IDENT + r")\s*(?P<end>[;{])")
PATH_ATTR = re.compile(r'#\[path\s*=\s*"([^"]+)"\]')


class Module:
    def __init__(self, path, file, is_dir_owner):
        self.path = path  # tuple of names from the crate root
        self.file = file
        # The folder where its children live.
        self.child_dir = file.parent if is_dir_owner else file.parent / file.stem
        self.children = {}
        self.text = ""
        self.raw = ""
        self.inline = []  # (start, end) spans of inline modules
        self.tests = []  # those of them under #[cfg(test)]


def load_crate(root_file):
    """The modules of the crate whose root is root_file: {path: Module}."""
    modules = {}

    def load(path, file, is_dir_owner):
        m = Module(path, file, is_dir_owner)
        m.raw = file.read_text(encoding="utf-8", errors="replace")
        m.text = strip(m.raw)
        modules[path] = m
        # The original text keeps the #[path] attributes' strings, which strip() blanks.
        for d in MOD_DECL.finditer(m.text):
            name = d.group("name")
            if d.group("end") == "{":
                # An inline module: its span, brace-matched.
                depth, j = 0, d.end() - 1
                while j < len(m.text):
                    if m.text[j] == "{":
                        depth += 1
                    elif m.text[j] == "}":
                        depth -= 1
                        if depth == 0:
                            break
                    j += 1
                m.inline.append((d.end(), j))
                if "cfg(test)" in re.sub(r"\s+", "", m.raw[d.start() : d.start() + len(d.group("attrs") or "")]):
                    m.tests.append((d.end(), j))
                continue
            if any(a <= d.start() < b for a, b in m.inline):
                continue  # a file module declared inside an inline one: rare; not followed
            attr = PATH_ATTR.search(m.raw[d.start() : d.start() + len(d.group("attrs") or "")])
            if attr:
                child = (file.parent / attr.group(1)).resolve()
                owner = child.name == "mod.rs"
            else:
                a, b = m.child_dir / f"{name}.rs", m.child_dir / name / "mod.rs"
                child, owner = (a, False) if a.exists() else (b, True)
            if child.exists():
                m.children[name] = path + (name,)
                load(path + (name,), child, owner)

    load((), root_file, True)
    return modules


def line_of(text, pos):
    return text.count("\n", 0, pos) + 1


def references(m):
    """(segments relative to nothing, i.e. resolved later; is_pub_use; offset) for each path in m."""
    refs = []
    uses = set()
    for u in USE.finditer(m.text):
        uses.update(range(u.start(), u.end()))
        for p in parse_use_tree(u.group("tree")):
            refs.append((p, bool(u.group("vis")), u.start("tree"), True))
    heads = ["crate", "super", "self"] + list(m.children)
    code = re.compile(r"(?<![\w:])(" + "|".join(map(re.escape, heads)) + r")((?:\s*::\s*" + IDENT + r")+)")
    for c in code.finditer(m.text):
        if c.start() in uses:
            continue
        segs = [c.group(1)] + [s for s in re.split(r"\s*::\s*", c.group(2)) if s]
        refs.append((segs, False, c.start(), False))
    return refs


def absolute(m, segs, offset, in_use):
    """The absolute path (from the crate root) that segs names in module m, or None (another crate)."""
    inline_depth = sum(1 for a, b in m.inline if a <= offset < b)
    base = list(m.path)
    if segs[0] == "crate":
        return segs[1:]
    if segs[0] in ("self", "super"):
        # Inside an inline module, `super` is the file's module.
        while segs and segs[0] in ("self", "super"):
            if segs[0] == "super":
                if inline_depth:
                    inline_depth -= 1
                else:
                    base = base[:-1]
            segs = segs[1:]
        return base + segs
    if segs[0] in m.children:
        return base + segs
    return None


def analyse(root_file, tests=True):
    modules = load_crate(root_file)
    # Re-exports: (module, name) -> absolute path.
    alias = {}
    refs = {}
    for path, m in modules.items():
        refs[path] = []
        for segs, is_pub, offset, in_use in references(m):
            if not tests and any(a <= offset < b for a, b in m.tests):
                continue
            a = absolute(m, segs, offset, in_use)
            if a is None or not a:
                continue
            if is_pub and in_use:
                alias[(path, a[-1])] = a
            else:
                refs[path].append((a, offset))
        # `pub use x as y;`: the alias is y.
        for u in USE.finditer(m.text):
            if u.group("vis"):
                for mm in re.finditer(r"(" + IDENT + r"(?:\s*::\s*" + IDENT + r")*)\s+as\s+(" + IDENT + ")", u.group("tree")):
                    segs = [s for s in re.split(r"\s*::\s*", mm.group(1)) if s]
                    a = absolute(m, segs, u.start(), True)
                    if a:
                        alias[(path, mm.group(2))] = a

    def resolve(a, seen=0):
        """The module that the absolute path a lands in."""
        cur = ()
        rest = list(a)
        while rest:
            nxt = cur + (rest[0],)
            if nxt in modules:
                cur, rest = nxt, rest[1:]
            elif (cur, rest[0]) in alias and seen < 20:
                return resolve(alias[(cur, rest[0])] + rest[1:], seen + 1)
            else:
                break
        return cur

    edges = defaultdict(list)  # (from, to) -> [(file, line, text)]
    for path, lst in refs.items():
        m = modules[path]
        for a, offset in lst:
            to = resolve(a)
            if to != path:
                ln = line_of(m.text, offset)
                edges[(path, to)].append((m.file, ln, m.raw.splitlines()[ln - 1].strip()))
    return modules, edges


def sccs(nodes, adj):
    index, low, on, stack, out, counter = {}, {}, set(), [], [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in adj[v]:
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
            out.append(comp)

    sys.setrecursionlimit(10000)
    for v in sorted(nodes):
        if v not in index:
            visit(v)
    return out


def shortest_cycle(start, adj, within):
    prev = {start: None}
    q = deque([start])
    while q:
        v = q.popleft()
        for w in sorted(adj[v]):
            if w not in within:
                continue
            if w == start:
                path = [v]
                while prev[path[-1]] is not None:
                    path.append(prev[path[-1]])
                return list(reversed(path)) + [start]
            if w not in prev:
                prev[w] = v
                q.append(w)
    return None


def name(p):
    return "::".join(p) if p else "(crate root)"


def targets(pkg_dir):
    """(target name, root file) of every target of the package in pkg_dir."""
    cargo = tomllib.loads((pkg_dir / "Cargo.toml").read_text())
    pkg = cargo.get("package", {}).get("name", pkg_dir.name)
    out = []
    lib = cargo.get("lib", {})
    lib_path = pkg_dir / lib.get("path", "src/lib.rs")
    if lib_path.exists():
        out.append((f"{pkg} (lib)", lib_path))
    declared = set()
    for kind, auto_dir, auto_key in (("bin", "src/bin", "autobins"), ("test", "tests", "autotests"),
                                     ("example", "examples", "autoexamples"), ("bench", "benches", "autobenches")):
        for t in cargo.get(kind, []):
            p = t.get("path")
            if p is None:
                base = pkg_dir / auto_dir
                p = base / f"{t['name']}.rs" if (base / f"{t['name']}.rs").exists() else base / t["name"] / "main.rs"
                if kind == "bin" and t["name"] == pkg and (pkg_dir / "src/main.rs").exists():
                    p = pkg_dir / "src/main.rs"
            p = (pkg_dir / p).resolve()
            declared.add(p)
            out.append((f"{pkg} ({kind} {t['name']})", p))
        if cargo.get("package", {}).get(auto_key, True) is False:
            continue
        base = pkg_dir / auto_dir
        auto = []
        if kind == "bin" and (pkg_dir / "src/main.rs").exists():
            auto.append((pkg, pkg_dir / "src/main.rs"))
        if base.is_dir():
            auto += [(f.stem, f) for f in sorted(base.glob("*.rs"))]
            auto += [(d.name, d / "main.rs") for d in sorted(base.iterdir()) if (d / "main.rs").exists()]
        for n, p in auto:
            if p.resolve() not in declared and p.resolve() != lib_path.resolve():
                out.append((f"{pkg} ({kind} {n})", p.resolve()))
    return pkg, out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--crate")
    ap.add_argument("--edges", action="store_true")
    ap.add_argument("--no-tests", action="store_true")
    args = ap.parse_args()
    ws = tomllib.loads((REPO / "Cargo.toml").read_text())["workspace"]
    found = 0
    crates = 0
    for member in ws.get("members", []):
        for pkg_dir in sorted(REPO.glob(member)):
            pkg, tgts = targets(pkg_dir)
            for label, root in tgts:
                if args.crate and args.crate not in (pkg, label) and f" {args.crate})" not in label:
                    continue
                crates += 1
                modules, edges = analyse(root, tests=not args.no_tests)
                if args.edges:
                    print(f"{label}: {root.relative_to(REPO)}, {len(modules)} modules")
                    for (a, b), where in sorted(edges.items()):
                        f, ln, _ = where[0]
                        print(f"  {name(a)} -> {name(b)}   ({f.relative_to(REPO)}:{ln})")
                depth = max((len(p) for p in modules), default=0)
                reported = set()
                for level in range(1, depth + 1):
                    cut = lambda p: p[:level]  # noqa: E731
                    adj = defaultdict(set)
                    nodes = {cut(p) for p in modules}
                    why = {}
                    for (a, b), where in edges.items():
                        ca, cb = cut(a), cut(b)
                        if ca != cb:
                            adj[ca].add(cb)
                            why.setdefault((ca, cb), where[0])
                    for comp in sccs(nodes, adj):
                        if len(comp) < 2:
                            continue
                        key = frozenset(comp)
                        if key in reported:
                            continue
                        reported.add(key)
                        found += 1
                        within = set(comp)
                        print(f"{label}: level {level}: a cycle of {len(comp)} modules: "
                              + ", ".join(name(c) for c in sorted(comp)))
                        cycles = []
                        for c in sorted(comp):
                            cyc = shortest_cycle(c, adj, within)
                            if cyc is None:
                                continue
                            k = cyc.index(min(cyc[:-1]))
                            norm = tuple(cyc[k:-1] + cyc[:k])
                            if norm not in cycles:
                                cycles.append(norm)
                        for cyc in cycles:
                            print("  " + " -> ".join(name(c) for c in cyc + (cyc[0],)))
                            for a, b in zip(cyc, cyc[1:] + (cyc[0],)):
                                f, ln, text = why[(a, b)]
                                print(f"      {name(a)} -> {name(b)}: {f.relative_to(REPO)}:{ln}: {text[:110]}")
    if found:
        print(f"module_cycles: {found} cycle(s) in {crates} crates")
        return 1
    print(f"module_cycles: no cycle between the modules of {crates} crates")
    return 0


if __name__ == "__main__":
    sys.exit(main())
