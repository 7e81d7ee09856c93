"""Diagnostics: every problem of a run, each pointing into the spec."""
from __future__ import annotations

from dataclasses import dataclass

ECHO_CHARS = 120  # source characters echoed under an error


@dataclass(frozen=True)
class Diagnostic:
    """One error or warning, where it was written."""
    severity: str  # "error" or "warning"
    pos: tuple     # (line, col), 1-based; a yamlsrc.At names a base spec's file
    message: str


class Diagnostics:
    """Collects errors and warnings so one run reports all of them."""

    def __init__(self, path: str, text: str):
        self.path = path
        self.lines = text.splitlines()
        self.items: list[Diagnostic] = []
        # the base specs of an `extends:` chain, in chain order: path -> lines
        self.sources: dict = {}

    def add_source(self, path: str, text: str) -> None:
        self.sources[path] = text.splitlines()

    @staticmethod
    def _keep(pos):
        return pos if getattr(pos, "src", None) is not None else tuple(pos)

    def error(self, pos, message: str) -> None:
        self.items.append(Diagnostic("error", self._keep(pos), message))

    def warn(self, pos, message: str) -> None:
        self.items.append(Diagnostic("warning", self._keep(pos), message))

    def file_of(self, pos) -> str:
        """The path of the file a position is in (the checked spec or a base)."""
        return getattr(pos, "src", None) or self.path

    def lines_of(self, pos) -> list:
        src = getattr(pos, "src", None)
        return self.sources.get(src, []) if src is not None else self.lines

    def where(self, d: Diagnostic) -> str:
        """FILE:LINE:COL of a diagnostic."""
        return f"{self.file_of(d.pos)}:{d.pos[0]}:{d.pos[1]}"

    @property
    def errors(self):
        return [d for d in self.items if d.severity == "error"]

    @property
    def warnings(self):
        return [d for d in self.items if d.severity == "warning"]

    def format(self, d: Diagnostic) -> str:
        line, col = d.pos
        lines = self.lines_of(d.pos)
        prefix = "" if d.severity == "error" else "warning: "
        out = f"{self.where(d)}: {prefix}{d.message}"
        if 1 <= line <= len(lines):
            src = lines[line - 1].rstrip("\n")
            caret = col - 1
            if len(src) > ECHO_CHARS:   # a crafted 100 kB line: show the part around the caret
                start = max(0, min(caret - ECHO_CHARS // 2, len(src) - ECHO_CHARS))
                src = ("..." if start else "") + src[start:start + ECHO_CHARS] + \
                      ("..." if start + ECHO_CHARS < len(src) else "")
                caret = caret - start + (3 if start else 0)
            out += f"\n    {src}\n    {' ' * caret}^"
        return out

    def render(self) -> str:
        files = [None] + list(self.sources)   # the checked spec first, then its bases
        ordered = sorted(self.items, key=lambda d: (files.index(getattr(d.pos, "src", None))
                                                    if getattr(d.pos, "src", None) in files else len(files),
                                                    tuple(d.pos), d.severity))
        return "\n".join(self.format(d) for d in ordered)


class SpecInvalid(Exception):
    """Raised by load_spec when the spec has errors; carries the diagnostics."""

    def __init__(self, diag: Diagnostics):
        super().__init__(diag.render())
        self.diag = diag
