"""Line numbers for TOML keys (``tomllib`` parses but forgets where things were).

:func:`key_lines` scans the text once and maps every table and key path to the
line it is defined on; array-of-tables elements get their index, so
``("nodes", 1, "inputs", "in")`` is the ``in`` key of the second ``[[nodes]]``
table's ``[nodes.inputs]``, whether written as a sub-table, a dotted key or an
inline table. Covers the TOML a graph file uses; anything it cannot place maps
to the nearest enclosing table.
"""

from __future__ import annotations

import re

_BARE = re.compile(r"[A-Za-z0-9_-]+")


def _split_key(text: str) -> list[str] | None:
    """``a."b.c".d`` -> ["a", "b.c", "d"]; None when it is not a key."""
    parts, i, text = [], 0, text.strip()
    while i < len(text):
        while i < len(text) and text[i] in " \t":
            i += 1
        if i >= len(text):
            return None
        if text[i] in "\"'":
            q = text[i]
            j = text.find(q, i + 1)
            if j < 0:
                return None
            parts.append(text[i + 1:j])
            i = j + 1
        else:
            m = _BARE.match(text, i)
            if not m:
                return None
            parts.append(m.group(0))
            i = m.end()
        while i < len(text) and text[i] in " \t":
            i += 1
        if i < len(text):
            if text[i] != ".":
                return None
            i += 1
    return parts or None


def _outside_strings(text: str):
    """``(index, character)`` of every character of ``text`` outside a quoted string
    (``"..."`` or ``'...'``, the quotes counted inside): the one scan that comments,
    ``=``, commas and brackets are looked for with."""
    quote = None
    for i, ch in enumerate(text):
        if quote:
            if ch == quote:
                quote = None
        elif ch in "\"'":
            quote = ch
        else:
            yield i, ch


def _strip_comment(line: str) -> str:
    for i, ch in _outside_strings(line):
        if ch == "#":
            return line[:i]
    return line


def _split_assignment(line: str) -> tuple[str, str] | None:
    for i, ch in _outside_strings(line):
        if ch == "=":
            return line[:i], line[i + 1:]
    return None


def _inline_keys(value: str) -> list[tuple[list[str], str]]:
    """Top-level ``key = value`` pairs of an inline table ``{ ... }`` (one level, one line)."""
    value = value.strip()
    if not value.startswith("{"):
        return []
    body = value[1:]
    items, start, end, depth = [], 0, len(body), 0
    for i, ch in _outside_strings(body):
        if ch in "[{":
            depth += 1
        elif ch in "]}":
            if depth == 0:
                end = i
                break
            depth -= 1
        elif ch == "," and depth == 0:
            items.append(body[start:i])
            start = i + 1
    items.append(body[start:end])
    out = []
    for item in items:
        kv = _split_assignment(item)
        if kv:
            key = _split_key(kv[0])
            if key:
                out.append((key, kv[1]))
    return out


def _bracket_balance(value: str) -> int:
    depth = 0
    for _, ch in _outside_strings(value):
        if ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
    return depth


def key_lines(text: str) -> dict[tuple, int]:
    lines: dict[tuple, int] = {}
    arrays: dict[tuple, int] = {}
    table: tuple = ()
    pending_depth = 0
    in_multiline: str | None = None

    def resolve(parts: list[str]) -> tuple:
        cur: tuple = ()
        for part in parts:
            cur = cur + (part,)
            if cur in arrays:
                cur = cur + (arrays[cur],)
        return cur

    for lineno, raw in enumerate(text.splitlines(), 1):
        if in_multiline:
            if in_multiline in raw:
                in_multiline = None
            continue
        line = _strip_comment(raw).strip()
        if pending_depth > 0:
            pending_depth += _bracket_balance(line)
            continue
        if not line:
            continue
        if line.startswith("[["):
            parts = _split_key(line[2:line.find("]]")] if "]]" in line else line[2:])
            if parts:
                key = resolve(parts[:-1]) + (parts[-1],)
                arrays[key] = arrays.get(key, -1) + 1
                table = key + (arrays[key],)
                lines.setdefault(key, lineno)
                lines[table] = lineno
            continue
        if line.startswith("["):
            parts = _split_key(line[1:line.find("]")] if "]" in line else line[1:])
            if parts:
                table = resolve(parts)
                lines.setdefault(table, lineno)
            continue
        kv = _split_assignment(line)
        if not kv:
            continue
        parts = _split_key(kv[0])
        if not parts:
            continue
        full = table + tuple(parts)
        for i in range(len(table) + 1, len(full) + 1):
            lines.setdefault(full[:i], lineno)
        value = kv[1].strip()
        for inner, _ in _inline_keys(value):
            lines.setdefault(full + tuple(inner), lineno)
        for q in ('"""', "'''"):
            if value.startswith(q) and value.count(q) == 1:
                in_multiline = q
        pending_depth = max(0, _bracket_balance(value))
    return lines


def line_of(lines: dict[tuple, int], path: tuple) -> int | None:
    """Line of ``path``, or of its nearest enclosing table that has one."""
    path = tuple(path)
    while path:
        if path in lines:
            return lines[path]
        path = path[:-1]
    return None
