"""fitted.yaml (`w2r-design fit`): the spec's text with each fitted value
written where the spec writes it and, in `parameters:`, each fitted
estimate's interval replaced by its fitted one with a `fitted:` text;
comments and layout kept, and the result validated."""
from __future__ import annotations

import re

from .fit_log import FitError


_NUMBER = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")


def yaml_num(v):
    # YAML reads 4e-09 as text: its floats need a point before the exponent
    t = f"{v:.4g}"
    if "e" in t and "." not in t:
        t = t.replace("e", ".0e", 1)
    return t


def _exact(v):
    """As the trial ran it: the twin's response jumps between neighbouring
    values (a guard fires a loop earlier), so the fitted spec holds the
    value itself, not a rounding of it."""
    return repr(float(v))


def _value_positions(spec_text, spec_path):
    """The spec's document with positions (w2r.codegen.yamlsrc); the spec
    was validated before, so the parse cannot fail here."""
    from w2r.codegen import yamlsrc

    class Quiet:
        def error(self, pos, message):
            raise FitError(f"{spec_path}:{pos[0]}: {message}")
        warn = error
    return yamlsrc.load(spec_text, Quiet())


def _node(doc, key):
    """(mapping holding the key's value, last part) for a dotted spec key."""
    from w2r.codegen.yamlsrc import LMap
    parts = key.split(".")
    n = doc
    for p in parts[:-1]:
        if not isinstance(n, LMap) or p not in n:
            return None, parts[-1]
        n = n[p]
    if not isinstance(n, LMap) or parts[-1] not in n:
        return None, parts[-1]
    return n, parts[-1]


def write_fitted(spec_text, spec_path, best, fitted_iv, dims, note):
    """The spec text with each fitted value replaced where it is written,
    and in parameters: each entry's estimate replaced by its fitted interval
    and a fitted: text (note(key) gives it). Comments and layout kept."""
    doc = _value_positions(spec_text, spec_path)
    lines = spec_text.split("\n")
    edits = []     # (line, col start, col end (exclusive, 0-based), new text)
    inserts = []   # (after line, text line)
    params = doc.get("parameters")
    for key, (plo, phi) in dims:
        node, last = _node(doc, key)
        if node is None:
            raise FitError(f"{spec_path}: it does not write {key} (its default is used): write the value in "
                           "the spec to fit it")
        line, col = node.pos(last)
        m = _NUMBER.match(lines[line - 1], col - 1)
        if not m:
            raise FitError(f"{spec_path}:{line}:{col}: no number where {key} is written")
        edits.append((line, col - 1, m.end(), _exact(best[key])))
        entry = params[key]
        lo, hi = fitted_iv[key]
        eline, ecol = entry.pos("estimate")
        src = lines[eline - 1]
        close = src.find("]", ecol - 1)
        if src[ecol - 1] != "[" or close < 0:
            raise FitError(f"{spec_path}:{eline}:{ecol}: parameters.{key}.estimate is not written as [lo, hi] on "
                           "one line, so fit cannot replace it")
        edits.append((eline, ecol - 1, close + 1, f"[{yaml_num(lo)}, {yaml_num(hi)}]"))
        text = '"' + note(key).replace("\\", "/").replace('"', "'") + '"'
        if "fitted" in entry:
            fline, fcol = entry.pos("fitted")
            fsrc = lines[fline - 1]
            if fsrc[fcol - 1] != '"' or not fsrc.rstrip().endswith('"'):
                raise FitError(f"{spec_path}:{fline}:{fcol}: parameters.{key}.fitted is not one double-quoted "
                               "line, so fit cannot replace it")
            edits.append((fline, fcol - 1, len(fsrc.rstrip()), text))
        elif eline == entry.keypos("estimate")[0] and eline != params.keypos(key)[0]:
            # a block entry: a fitted: line under estimate:, as indented
            kline, kcol = entry.keypos("estimate")
            inserts.append((kline, " " * (kcol - 1) + "fitted: " + text))
        else:
            # a flow entry {estimate: [...], basis: "..."}: before its }
            end = src.rfind("}")
            if end < 0 or params.keypos(key)[0] != eline:
                raise FitError(f"{spec_path}:{eline}: parameters.{key} is laid out in a way fit cannot extend "
                               "with a fitted: text (write it as a block or a one-line {...})")
            edits.append((eline, end, end, ", fitted: " + text))
    for line, a, b, new in sorted(edits, key=lambda e: (e[0], -e[1])):
        src = lines[line - 1]
        lines[line - 1] = src[:a] + new + src[b:]
    for after, text in sorted(inserts, reverse=True):
        lines.insert(after, text)
    return "\n".join(lines)


def verify(text, spec_path, best, fitted_iv):
    """fitted.yaml must validate and hold the fitted values and intervals."""
    from w2r.codegen import check_spec_text

    from ..params import resolve
    model, diag = check_spec_text(text, spec_path, prefix=".w2r-fitted-")
    if model is None:
        raise RuntimeError("the fitted spec does not validate: " + diag.render())
    est = dict(model.parameters)
    for k, v in best.items():
        got = float(resolve(model, k))
        if got != float(v) or "fitted" not in est[k]:
            raise RuntimeError(f"the fitted spec holds {k} = {got}, the fit found {v!r}")
    return model
