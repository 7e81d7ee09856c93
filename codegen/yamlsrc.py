"""YAML loading that keeps source positions and refuses duplicate keys.

PyYAML silently keeps the last of two equal keys; a spec that says a gain
twice is a spec with a bug, so the composer's node tree is walked by hand and
every mapping checked. Values come back as plain Python data, with mappings
and lists carrying the (line, col) of each entry for error messages.

Hostile input is bounded: PyYAML composes and this module builds by
recursion, and aliases repeat whole subtrees, so nesting depth, alias cycles,
the expanded size and the magnitude of integers are limited here, each with a
positioned error instead of a RecursionError, a MemoryError or an
OverflowError later on.
"""
from __future__ import annotations

# PyYAML is imported by the first load() (_parser): LMap and LList need no
# parser, and a process that only unpickles a cached model (w2r-hil run)
# never parses YAML.
yaml = None
_LOADER = None
_CLOADER = None

Pos = tuple  # (line, col), both 1-based


class At(tuple):
    """(line, col) in another file than the one being checked: a base spec
    named by `extends:`. Compares and unpacks as a plain (line, col), so the
    passes need not know; Diagnostics prints src's path and line."""

    def __new__(cls, pos, src: str):
        self = super().__new__(cls, pos)
        self.src = src
        return self

    def __getnewargs__(self):   # pickled models (the HIL's cache) keep the file
        return (tuple(self), self.src)


def at(like, line: int, col: int) -> Pos:
    """(line, col) in the same file as position `like`."""
    src = getattr(like, "src", None)
    return At((line, col), src) if src is not None else (line, col)

# The default spec nests 7 levels deep and builds about 440 nodes; these
# leave room for any real robot and stop a crafted one long before Python's
# recursion limit or the memory of a small machine.
MAX_DEPTH = 64
MAX_NODES = 100_000
# Every number a spec holds is far below this; 2**53 is also where a float
# stops holding every integer, so anything above it would silently change.
MAX_INT = 2 ** 53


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


def _pos(node, src=None) -> Pos:
    pos = (node.start_mark.line + 1, node.start_mark.column + 1)
    return At(pos, src) if src is not None else pos


class _Limit(Exception):
    """A bound was exceeded; stops the whole load (pos, message)."""

    def __init__(self, pos: Pos, message: str):
        super().__init__(message)
        self.pos = pos
        self.message = message


def _loader_class(yaml):
    class _Loader(yaml.SafeLoader):
        """SafeLoader whose composer refuses to nest deeper than MAX_DEPTH."""

        def __init__(self, stream):
            super().__init__(stream)
            self._depth = 0

        def compose_node(self, parent, index):
            self._depth += 1
            try:
                if self._depth > MAX_DEPTH:
                    mark = self.peek_event().start_mark
                    raise _Limit((mark.line + 1, mark.column + 1),
                                 f"YAML nesting deeper than {MAX_DEPTH} levels (a gait spec needs about 7)")
                return super().compose_node(parent, index)
            finally:
                self._depth -= 1
    return _Loader


def _parser():
    """The composer class, importing PyYAML on first use."""
    global yaml, _LOADER, _CLOADER
    if _LOADER is None:
        import yaml as pyyaml
        yaml = pyyaml
        _LOADER = _loader_class(pyyaml)
        if getattr(pyyaml, "__with_libyaml__", False):
            _CLOADER = _c_loader_class(pyyaml)
    return _LOADER


# Scalars whose tag is remembered (value, plain/quoted): the resolver is
# a pure function of them (SafeLoader has no path resolvers), and a spec's
# values repeat (units, booleans, the same numbers) across a load and
# across the specs of one process. Short values only, and a bounded count.
_RESOLVED_MAX = 4096
_RESOLVED_LEN = 64


def _c_loader_class(yaml):
    base = yaml.CSafeLoader.resolve
    resolved: dict = {}

    class _CLoader(yaml.CSafeLoader):
        """CSafeLoader whose composer (C) asks the Python resolver once per
        distinct short scalar: ~600 regex resolutions were a fifth of
        composing gait.yaml. The tags are the resolver's own."""

        def resolve(self, kind, value, implicit):
            if kind is not yaml.ScalarNode or len(value) > _RESOLVED_LEN:
                return base(self, kind, value, implicit)
            key = (value, implicit)
            tag = resolved.get(key)
            if tag is None:
                if len(resolved) >= _RESOLVED_MAX:
                    resolved.clear()
                tag = resolved[key] = base(self, kind, value, implicit)
            return tag
    # a path resolver would make a tag depend on where the scalar sits
    return yaml.CSafeLoader if yaml.CSafeLoader.yaml_path_resolvers else _CLoader


_SLOW = object()
# Where libyaml and PyYAML's own scanner could disagree on a character's
# meaning or on the column it sits in: line-break variants, tabs, control
# characters, a byte-order mark. Specs holding one take PyYAML's path.
_UNUSUAL = frozenset("\r\t\x85\u2028\u2029\ufeff") | frozenset(map(chr, range(32))) - {"\n"}


def _compose_fast(text: str):
    """The node tree by libyaml (PyYAML's C parser, ~20x faster than its
    Python one: most of a cold `w2r-codegen` and of a corpus of specs), or
    _SLOW where the Python composer must decide: a spec with an unusual
    character, nesting near MAX_DEPTH (libyaml's composer recurses in C
    with no bound; its event parser does not), or any error, so every
    message and position reads exactly as PyYAML's own words it. Both
    composers build the same nodes (the Python resolver tags scalars for
    both) with the same line and column marks."""
    _parser()
    if not getattr(yaml, "__with_libyaml__", False) or not _UNUSUAL.isdisjoint(text):
        return _SLOW
    try:
        if _depth_reaches(text, MAX_DEPTH // 2):
            return _SLOW
        return yaml.compose(text, Loader=_CLOADER)
    except (yaml.YAMLError, ValueError, RecursionError):
        return _SLOW


def _depth_reaches(text: str, limit: int) -> bool:
    """Whether text's collections nest limit deep, from libyaml's events.
    The parser's own get_event, classes compared by identity: yaml.parse's
    generator (check_event, then get_event) and isinstance against the
    event base classes took twice as long, a quarter of a spec's load."""
    parser = yaml.CSafeLoader(text)
    get = parser.get_event
    starts = (yaml.MappingStartEvent, yaml.SequenceStartEvent)
    ends = (yaml.MappingEndEvent, yaml.SequenceEndEvent)
    end = yaml.StreamEndEvent
    depth = 0
    try:
        while True:
            c = get().__class__
            if c in starts:
                depth += 1
                if depth >= limit:
                    return True
            elif c in ends:
                depth -= 1
            elif c is end:
                return False
    finally:
        parser.dispose()


# Tags whose values are built by calling their constructor directly:
# construct_object's bookkeeping (memo, recursion guard, generators) serves
# collections, which _Builder makes itself, and was a third of the build.
# Every other tag (timestamps, binary, errors) goes through it.
_PLAIN_TAGS = tuple(f"tag:yaml.org,2002:{t}" for t in ("str", "int", "float", "bool", "null"))
# construct_yaml_str of a scalar node is its value (construct_scalar's own
# return): most of a spec's scalars (every key) are taken as they are.
_STR_TAG = _PLAIN_TAGS[0]


_TAG_WANTS = {"int": "an integer (e.g. 3, -2, 0x1f)", "float": "a number (e.g. 1.5, -2e3, .inf)",
              "bool": "true or false", "null": "empty, null or ~", "timestamp": "a date (YYYY-MM-DD[ HH:MM:SS])",
              "binary": "base64 text"}


def _bad_tagged(node, exc) -> str:
    """The sentence for a scalar its explicit tag's constructor refused."""
    tag = node.tag.rsplit(":", 1)[-1]
    text = node.value if len(node.value) <= 24 else node.value[:20] + "..."
    digits = node.value.lstrip("+-").replace("_", "")
    if tag == "int" and digits.isdigit() and digits.isascii() and len(digits) > 4000:
        return f"number '{node.value[:20]}...' is too large ({len(node.value)} digits)"
    wants = _TAG_WANTS.get(tag, f"a valid !!{tag} value")
    why = f" ({exc})" if tag == "timestamp" and isinstance(exc, ValueError) and str(exc) else ""
    return f"{text!r} is tagged !!{tag} but is not {wants}{why}"


class _Builder:
    def __init__(self, diag, src=None):
        self.diag = diag
        self.src = src
        self.ctor = yaml.SafeLoader("")
        self.plain = {tag: self.ctor.yaml_constructors[tag] for tag in _PLAIN_TAGS}
        self.nodes = 0
        self.path: list = []    # the nodes being built, outermost first

    def _p(self, node) -> Pos:
        return _pos(node, self.src)

    def build(self, node):
        # Aliases make the composed graph share nodes; building expands them,
        # so the bounds are checked on the expanded tree.
        self.nodes += 1
        if self.nodes > MAX_NODES:
            raise _Limit(self._p(node), f"the spec expands to more than {MAX_NODES:,} YAML nodes "
                         "(aliases repeat whole subtrees); the default spec has about 440")
        if isinstance(node, (yaml.MappingNode, yaml.SequenceNode)):
            if node in self.path:    # nodes compare by identity
                raise _Limit(self._p(self.path[-1]), "a YAML alias refers to a collection that contains it "
                             f"(the anchor on line {self._p(node)[0]}): the value would be infinite")
            if len(self.path) >= MAX_DEPTH:
                raise _Limit(self._p(node), f"YAML nesting deeper than {MAX_DEPTH} levels once aliases are "
                             "expanded (a gait spec needs about 7)")
            self.path.append(node)
            try:
                return self._collection(node)
            finally:
                self.path.pop()
        return self._scalar(node)

    def _scalar(self, node):
        if node.tag == _STR_TAG:
            return node.value
        if node.tag == "!secret":   # a name in secrets.yaml (codegen/wifi.py), never its value
            from .wifi import Secret
            return Secret(str(node.value).strip(), self._p(node))
        make = self.plain.get(node.tag)
        try:
            value = make(self.ctor, node) if make else self.ctor.construct_object(node, deep=True)
        except yaml.constructor.ConstructorError:
            raise
        except (ValueError, IndexError, KeyError, AttributeError, TypeError, OverflowError) as exc:
            # PyYAML's constructors trust the resolver: an explicit tag on a
            # value it would not resolve so (`!!int ''`, `!!bool maybe`)
            # fails inside them with whatever the conversion raised.
            raise _Limit(self._p(node), _bad_tagged(node, exc)) from None
        if isinstance(value, int) and not isinstance(value, bool) and abs(value) > MAX_INT:
            text = node.value if len(node.value) <= 24 else node.value[:20] + "..."
            raise _Limit(self._p(node), f"number {text} is too large: no value in a gait spec exceeds 2^53")
        return value

    def _collection(self, node):
        if isinstance(node, yaml.MappingNode):
            out = LMap(self._p(node))
            seen: dict = {}
            for knode, vnode in node.value:
                if knode.tag == "tag:yaml.org,2002:merge":
                    self.diag.error(self._p(knode), "YAML merge keys ('<<') are not supported in a gait spec")
                    continue
                key = self.build(knode)
                if isinstance(key, (LMap, LList)):
                    self.diag.error(self._p(knode), "a mapping key must be a plain scalar")
                    continue
                kpos = self._p(knode)
                if key in seen:
                    first = seen[key]
                    self.diag.error(kpos, f"duplicate key '{key}' (first defined on line {first[0]}); "
                                    "YAML would silently keep only the last one")
                    continue
                seen[key] = kpos
                out[key] = self.build(vnode)
                out._keypos[key] = kpos
                out._valpos[key] = self._p(vnode)
            return out
        out = LList(self._p(node))
        for item in node.value:
            out.append(self.build(item))
            out._pos.append(self._p(item))
        return out


def load(text: str, diag, src=None):
    """Parse YAML text; syntax errors and duplicate keys go to diag.

    src: the path of the file when it is not the one diag checks (a base
    spec named by `extends:`); its positions then carry it (At).
    Returns the located document, or None when it cannot be parsed at all.
    """
    loader = _parser()

    def error(pos, message):
        diag.error(At(pos, src) if src is not None else pos, message)

    try:
        node = _compose_fast(text)
        if node is _SLOW:
            node = yaml.compose(text, Loader=loader)
    except _Limit as exc:
        error(exc.pos, exc.message)
        return None
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        pos = (mark.line + 1, mark.column + 1) if mark else (1, 1)
        problem = exc.problem or "invalid YAML"
        if exc.context:
            cm = exc.context_mark
            where = f" started on line {cm.line + 1}" if cm is not None and mark is not cm else ""
            problem = f"{problem} ({exc.context.replace('while ', '')}{where})"
        error(pos, f"YAML syntax error: {problem}")
        return None
    except yaml.YAMLError as exc:  # reader errors (bad bytes) carry no mark
        error((1, 1), f"YAML error: {exc}")
        return None
    if node is None:
        error((1, 1), "the spec is empty")
        return None
    try:
        doc = _Builder(diag, src).build(node)
        if doc is None:
            # `---` alone, `~`, `null`: a document that holds nothing
            error((1, 1), "the spec is empty: its YAML document holds no value (a gait spec is a mapping of "
                              "sections: robot, legs, imu, ...)")
        return doc
    except _Limit as exc:
        diag.error(exc.pos, exc.message)   # already positioned in src
        return None
    except yaml.constructor.ConstructorError as exc:
        mark = exc.problem_mark
        error((mark.line + 1, mark.column + 1) if mark else (1, 1), f"YAML error: {exc.problem}")
        return None
