"""YAML loading that keeps source positions and refuses duplicate keys.

PyYAML silently keeps the last of two equal keys; a spec that says a gain
twice is a spec with a bug, so the composer's node tree is walked by hand and
every mapping checked. Values come back as plain Python data, with mappings
and lists carrying the (line, col) of each entry for error messages.
"""
from __future__ import annotations

import yaml

Pos = tuple  # (line, col), both 1-based


class LMap(dict):
    """A mapping that remembers where each key and value was written."""

    def __init__(self, pos_self: Pos):
        super().__init__()
        self.pos_self = pos_self
        self._keypos: dict = {}
        self._valpos: dict = {}

    def pos(self, key) -> Pos:
        return self._valpos.get(key, self.pos_self)

    def keypos(self, key) -> Pos:
        return self._keypos.get(key, self.pos_self)


class LList(list):
    """A sequence that remembers where each item was written."""

    def __init__(self, pos_self: Pos):
        super().__init__()
        self.pos_self = pos_self
        self._pos: list = []

    def pos(self, i: int) -> Pos:
        return self._pos[i] if 0 <= i < len(self._pos) else self.pos_self


class YamlProblem(Exception):
    def __init__(self, pos: Pos, message: str):
        super().__init__(message)
        self.pos = pos
        self.message = message


def _pos(node) -> Pos:
    return (node.start_mark.line + 1, node.start_mark.column + 1)


class _Builder:
    def __init__(self, diag):
        self.diag = diag
        self.ctor = yaml.SafeLoader("")

    def build(self, node):
        if isinstance(node, yaml.MappingNode):
            out = LMap(_pos(node))
            seen: dict = {}
            for knode, vnode in node.value:
                if knode.tag == "tag:yaml.org,2002:merge":
                    self.diag.error(_pos(knode), "YAML merge keys ('<<') are not supported in a gait spec")
                    continue
                key = self.build(knode)
                if isinstance(key, (LMap, LList)):
                    self.diag.error(_pos(knode), "a mapping key must be a plain scalar")
                    continue
                if key in seen:
                    first = seen[key]
                    self.diag.error(_pos(knode), f"duplicate key '{key}' (first defined on line {first[0]}); "
                                    "YAML would silently keep only the last one")
                    continue
                seen[key] = _pos(knode)
                out[key] = self.build(vnode)
                out._keypos[key] = _pos(knode)
                out._valpos[key] = _pos(vnode)
            return out
        if isinstance(node, yaml.SequenceNode):
            out = LList(_pos(node))
            for item in node.value:
                out.append(self.build(item))
                out._pos.append(_pos(item))
            return out
        return self.ctor.construct_object(node, deep=True)


def load(text: str, diag):
    """Parse YAML text; syntax errors and duplicate keys go to diag.

    Returns the located document, or None when it cannot be parsed at all.
    """
    try:
        node = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        pos = (mark.line + 1, mark.column + 1) if mark else (1, 1)
        problem = exc.problem or "invalid YAML"
        if exc.context:
            cm = exc.context_mark
            where = f" started on line {cm.line + 1}" if cm is not None and mark is not cm else ""
            problem = f"{problem} ({exc.context.replace('while ', '')}{where})"
        diag.error(pos, f"YAML syntax error: {problem}")
        return None
    except yaml.YAMLError as exc:  # reader errors (bad bytes) carry no mark
        diag.error((1, 1), f"YAML error: {exc}")
        return None
    if node is None:
        diag.error((1, 1), "the spec is empty")
        return None
    try:
        return _Builder(diag).build(node)
    except yaml.constructor.ConstructorError as exc:
        mark = exc.problem_mark
        diag.error((mark.line + 1, mark.column + 1) if mark else (1, 1), f"YAML error: {exc.problem}")
        return None
