"""The front end of the ST interpreter: blark's parse tree of POUs and TYPE blocks.

See ``codegen.interpreter`` for why declarations and statements are parsed by *shape* (a
fragment with its identifiers and numbers replaced by placeholders, parsed once by blark and
cached) and why long array initialisers are read by a literal reader here.
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import os
import pickle
import re
import tempfile
from pathlib import Path

from codegen.st.errors import StError, StParseError, StTypeError

__all__ = ["strip_comments", "split_configuration", "parse_pous", "parse_types", "ParsedPou",
           "TypeDecl", "shapes"]


_COMMENT = re.compile(r"\(\*.*?\*\)", re.S)
_POU_RE = re.compile(r"\b(FUNCTION_BLOCK|FUNCTION|PROGRAM)\b(.*?)\bEND_\1\b", re.S | re.I)
_CONFIG_RE = re.compile(r"\bCONFIGURATION\b.*?\bEND_CONFIGURATION\b", re.S | re.I)
_TYPE_BLOCK_RE = re.compile(r"\bTYPE\b(.*?)\bEND_TYPE\b", re.S | re.I)
_TYPE_DECL_RE = re.compile(r"^\s*(\w+)\s*:\s*ARRAY\s*\[\s*(-?\d+)\s*\.\.\s*(-?\d+)\s*\]"
                           r"\s*OF\s+(\w+)\s*;\s*$", re.S | re.I)
_SECTION_RE = re.compile(
    r"\b(VAR_INPUT|VAR_OUTPUT|VAR_IN_OUT|VAR_TEMP|VAR_EXTERNAL|VAR_GLOBAL|VAR)\b"
    r"((?:\s+(?:CONSTANT|RETAIN|NON_RETAIN|PERSISTENT))?)(.*?)\bEND_VAR\b", re.S | re.I)
_ARRAY_INIT = re.compile(r":=\s*\[([^\[\]]*)\]", re.S)
_NEST = re.compile(r"\b(IF|FOR|WHILE|REPEAT|CASE|END_IF|END_FOR|END_WHILE|END_REPEAT|"
                   r"END_CASE)\b|;", re.I)
_TOKEN = re.compile(r"[A-Za-z_]\w*|\d+\.\d+(?:[eE][+-]?\d+)?|\d+")
#: Words kept as they are in a shape (keywords and names of standard functions/types).
_KEEP = {
    "IF", "THEN", "ELSIF", "ELSE", "END_IF", "FOR", "TO", "BY", "DO", "END_FOR", "WHILE",
    "END_WHILE", "REPEAT", "UNTIL", "END_REPEAT", "CASE", "OF", "END_CASE", "AND", "OR",
    "XOR", "NOT", "MOD", "TRUE", "FALSE", "RETURN", "EXIT", "ARRAY", "BOOL", "SINT", "INT",
    "DINT", "LINT", "USINT", "UINT", "UDINT", "ULINT", "REAL", "LREAL", "BYTE", "WORD",
    "DWORD", "LWORD", "TIME", "STRING", "ABS", "MIN", "MAX", "LIMIT", "SEL", "SQRT", "TRUNC",
    "AT", "CONSTANT", "RETAIN", "STRUCT", "END_STRUCT", "REF_TO", "POINTER", "E",
}


def strip_comments(text: str) -> str:
    """Comments replaced by blanks (line breaks kept)."""
    return _COMMENT.sub(lambda m: re.sub(r"[^\n]", " ", m.group(0)), text)


def split_configuration(text: str) -> tuple[str, str]:
    """(the POUs, the CONFIGURATION block): blark parses POUs but not a configuration."""
    m = _CONFIG_RE.search(strip_comments(text))
    if m is None:
        return text, ""
    return text[:m.start()] + text[m.end():], text[m.start():m.end()]


def read_literal(s: str):
    s = s.strip()
    up = s.upper()
    if up == "TRUE":
        return True
    if up == "FALSE":
        return False
    neg = s.startswith("-")
    body = s[1:].strip() if neg or s.startswith("+") else s
    if "#" in body:
        tname, _, body = body.partition("#")
        if tname.upper() not in ("DINT", "INT", "LINT", "SINT", "REAL", "LREAL", "BOOL"):
            base = int(tname)
            v = int(body.replace("_", ""), base)
            return -v if neg else v
    body = body.replace("_", "")
    if re.fullmatch(r"\d+", body):
        v = int(body)
    elif re.fullmatch(r"\d+\.\d+(?:[eE][+-]?\d+)?", body):
        v = float(body)
    else:
        raise StParseError(f"not a literal in an array initialiser: {s!r}")
    return -v if neg else v


def _array_literals(text: str) -> list:
    out = []
    for item in text.split(","):
        item = item.strip()
        m = re.fullmatch(r"(\d+)\s*\((.*)\)", item, re.S)
        if m:
            out += [read_literal(m.group(2))] * int(m.group(1))
        elif item:
            out.append(read_literal(item))
        else:
            raise StParseError("empty element in an array initialiser (the grammar has "
                               "none: IEC 61131-3 3rd ed. 6.4.4.5)")
    return out


class _ShapeParser:
    """blark parses of declaration/statement shapes, memoised (memory and disk)."""

    def __init__(self):
        import blark
        from blark.parse import get_parser

        self.parser = get_parser()
        self.memo: dict[str, object] = {}
        self.version = getattr(blark, "__version__", "?")
        cache = os.environ.get("TMV_FTC_BLARK_CACHE", "")
        if cache.lower() in ("off", "0", "no"):
            self.dir = None
        else:
            self.dir = Path(cache) if cache else Path(tempfile.gettempdir()) / \
                "tmv-ftc-blark-cache"

    def _parse(self, text: str, start: str | None):
        from blark.parse import parse_source_code

        r = parse_source_code(text, parser=self.parser, starting_rule=start)
        if r.exception is not None:
            raise StParseError(f"blark cannot parse:\n{text}\n{r.exception}")
        return r.transform()

    def get(self, text: str, start: str | None):
        key = f"{start}\n{text}"
        hit = self.memo.get(key)
        if hit is not None:
            return hit
        path = None
        if self.dir is not None:
            h = hashlib.sha256(f"{self.version}\n{key}".encode()).hexdigest()
            path = self.dir / h[:2] / f"{h}.pickle"
            if path.exists():
                try:
                    hit = pickle.loads(path.read_bytes())
                except Exception:  # noqa: BLE001 - a broken cache entry is parsed again
                    hit = None
        if hit is None:
            hit = self._parse(text, start)
            if path is not None:
                try:
                    path.parent.mkdir(parents=True, exist_ok=True)
                    tmp = path.with_suffix(f".{os.getpid()}.tmp")
                    tmp.write_bytes(pickle.dumps(hit))
                    tmp.replace(path)
                except Exception:  # noqa: BLE001 - the cache is optional
                    pass
        self.memo[key] = hit
        return hit


_SHAPES: _ShapeParser | None = None


def shapes() -> _ShapeParser:
    global _SHAPES
    if _SHAPES is None:
        _SHAPES = _ShapeParser()
    return _SHAPES


def _canonical(text: str) -> tuple[str, dict[str, str]]:
    """The shape of a fragment: identifiers and numbers replaced by numbered placeholders."""
    mapping: dict[str, str] = {}
    counter = [0]

    def sub(m):
        tok = m.group(0)
        if tok[0].isalpha() or tok[0] == "_":
            if tok.upper() in _KEEP or "_TO_" in tok.upper():
                return tok
            ph = f"zq{counter[0]}"
        elif "." in tok:
            ph = f"7.{counter[0] + 1}" + ("E+01" if "e" in tok.lower() else "")
        else:
            ph = f"{9000001 + counter[0]}"
        counter[0] += 1
        mapping[ph] = tok
        return ph

    canon = _TOKEN.sub(sub, " ".join(text.split()))
    return canon, mapping


def _substitute(obj, mapping: dict[str, str]):
    """Deep copy of a parse-tree fragment with the placeholder tokens replaced."""
    import lark

    if isinstance(obj, lark.Token):
        orig = mapping.get(str(obj))
        return lark.Token(obj.type, orig) if orig is not None else obj
    if isinstance(obj, list):
        return [_substitute(x, mapping) for x in obj]
    if isinstance(obj, tuple):
        return tuple(_substitute(x, mapping) for x in obj)
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        new = copy.copy(obj)
        for f in dataclasses.fields(obj):
            if f.name == "meta":
                continue
            v = getattr(obj, f.name)
            if isinstance(v, (list, tuple, lark.Token)) or dataclasses.is_dataclass(v):
                setattr(new, f.name, _substitute(v, mapping))
        return new
    return obj


def _split_statements(body: str) -> list[tuple[int, str]]:
    """The top-level statements of a POU body: (offset of the statement's first character
    in ``body``, text)."""
    out, depth, start = [], 0, 0

    def add(a: int, b: int) -> None:
        piece = body[a:b]
        text = piece.strip()
        if text and text != ";":
            out.append((a + len(piece) - len(piece.lstrip()), text))

    for m in _NEST.finditer(body):
        tok = m.group(0).upper()
        if tok == ";":
            if depth == 0:
                add(start, m.end())
                start = m.end()
        elif tok.startswith("END_"):
            depth -= 1
        else:
            depth += 1
    add(start, len(body))
    return out


def _parse_statement(text: str):
    from blark import transform as tf

    canon, mapping = _canonical(text)
    tree = shapes().get(canon, "statement_list")
    stl = tree.items[0] if isinstance(tree, tf.SourceCode) else tree
    if not isinstance(stl, tf.StatementList) or len(stl.statements) != 1:
        raise StParseError(f"expected one statement: {text!r}")
    return _substitute(stl.statements[0], mapping)


_SECTION_HEAD = {"VAR_INPUT": "VAR_INPUT", "VAR_OUTPUT": "VAR_OUTPUT",
                 "VAR_IN_OUT": "VAR_IN_OUT", "VAR_TEMP": "VAR_TEMP", "VAR": "VAR"}


def _parse_decl(head: str, text: str):
    canon, mapping = _canonical(text)
    src = f"FUNCTION_BLOCK zqfb\n{head}\n{canon}\nEND_VAR\nEND_FUNCTION_BLOCK\n"
    tree = shapes().get(src, None)
    items = tree.items[0].declarations[0].items
    if len(items) != 1:
        raise StParseError(f"expected one declaration: {text!r}")
    return _substitute(items[0], mapping)


@dataclasses.dataclass
class ParsedPou:
    decl: object          # blark Function / FunctionBlock / Program
    kind: str             # function, function_block, program
    name: str
    #: (POU name upper, variable name upper) -> literal list of an array initialiser
    array_inits: dict
    #: the line of the POU header, of each top-level statement (by ``id``) and of each
    #: declared variable (upper case) in the source text
    line: int = 0
    stmt_lines: dict = dataclasses.field(default_factory=dict)
    decl_lines: dict = dataclasses.field(default_factory=dict)


def line_at(text: str, offset: int) -> int:
    return text.count("\n", 0, offset) + 1


def with_line(exc: StError, line: int) -> StError:
    if exc.line is None:
        exc.line = line
    return exc


@dataclasses.dataclass(frozen=True)
class TypeDecl:
    """``name : ARRAY[lo..hi] OF base;`` of a ``TYPE ... END_TYPE`` block (the only derived
    data type the generated code declares)."""

    name: str
    lo: int
    hi: int
    base: str


def parse_types(text: str) -> list[TypeDecl]:
    """The array type declarations of the ``TYPE ... END_TYPE`` blocks of ``text``; each
    block is parsed by blark too, so that its syntax is the standard's."""
    from blark.parse import parse_source_code

    out = []
    clean = strip_comments(text)
    for m in _TYPE_BLOCK_RE.finditer(clean):
        line = line_at(clean, m.start())
        r = parse_source_code(m.group(0) + "\n", parser=shapes().parser)
        if r.exception is not None:
            raise with_line(StParseError(f"blark cannot parse the TYPE block: "
                                          f"{r.exception}"), line)
        for decl in (d.strip() for d in m.group(1).split(";")):
            if not decl:
                continue
            dm = _TYPE_DECL_RE.match(decl + ";")
            if dm is None:
                raise with_line(StTypeError(f"unsupported type declaration {decl!r} (arrays "
                                             f"of elementary types only)"), line)
            out.append(TypeDecl(dm.group(1), int(dm.group(2)), int(dm.group(3)),
                                dm.group(4).upper()))
    return out


# long function: the parser's dispatch over the POU kinds and their sections, one
# branch each, as IEC 61131-3 §3 lists them
def parse_pous(text: str) -> list[ParsedPou]:
    """Every FUNCTION / FUNCTION_BLOCK / PROGRAM of ``text`` as blark parse trees (TYPE
    blocks are read by ``parse_types``)."""
    from blark.parse import parse_source_code

    clean = strip_comments(text)
    if "//" in clean:
        raise StParseError("'//' comments are not strict IEC 61131-3 (2nd edition)")
    clean = _TYPE_BLOCK_RE.sub(lambda m: re.sub(r"[^\n]", " ", m.group(0)), clean)
    pous = []
    for m in _POU_RE.finditer(clean):
        kind_kw = m.group(1).upper()
        inner = m.group(2)
        pou_line = line_at(clean, m.start())
        head_end = inner.find("\n")
        head = inner[:head_end if head_end >= 0 else len(inner)]
        hm = re.match(r"\s*(\w+)\s*(?::\s*(\w+))?\s*$", head)
        if not hm:
            raise with_line(StParseError(f"cannot read the POU header {kind_kw}{head!r}"),
                             pou_line)
        name = hm.group(1)
        rest = inner[len(head):]
        rest_at = m.start(2) + len(head)
        sections = []
        pos = 0
        arrays = {}
        decl_lines = {}
        for sm in _SECTION_RE.finditer(rest):
            if rest[pos:sm.start()].strip():
                break  # the body starts
            decls_text = sm.group(3)
            for vm in re.finditer(r"(?:^|;)\s*(\w+)\s*:", decls_text):
                decl_lines.setdefault(vm.group(1).upper(),
                                      line_at(clean, rest_at + sm.start(3) + vm.start(1)))

            def grab(am, _name=name, _text=decls_text, _arrays=arrays, _lines=decl_lines,
                     _at=pou_line):
                # the variable name is the identifier before ':' of this declaration
                before = _text[:am.start()]
                vm = re.search(r"(\w+)\s*:[^;:]*$", before)
                if not vm:
                    raise StParseError(f"array initialiser without a variable in {_name}")
                try:
                    _arrays[(_name.upper(), vm.group(1).upper())] = \
                        _array_literals(am.group(1))
                except StError as exc:
                    exc.args = (f"{_name}.{vm.group(1)}: {exc.args[0]}",)
                    raise with_line(exc, _lines.get(vm.group(1).upper(), _at)) from None
                return ""

            decls_text = _ARRAY_INIT.sub(grab, decls_text)
            sections.append((sm.group(1).upper(), sm.group(2).strip().upper(),
                             [d.strip() + ";" for d in decls_text.split(";") if d.strip()]))
            pos = sm.end()
        body = rest[pos:]
        skel = [f"{kind_kw} {head.strip()}"]
        for kw, attr, _ in sections:
            # one placeholder declaration keeps the block's kind unambiguous
            skel += [f"{kw} {attr}".strip(), "zqdummy : BOOL;", "END_VAR"]
        skel.append(f"END_{kind_kw}")
        r = parse_source_code("\n".join(skel) + "\n", parser=shapes().parser)
        if r.exception is not None:
            raise with_line(StParseError(f"blark cannot parse the header of {name}: "
                                          f"{r.exception}"), pou_line)
        decl = r.transform().items[0]
        for blk, (kw, attr, items) in zip(decl.declarations, sections):
            head_kw = f"{kw} {attr}".strip()
            parsed = []
            for d in items:
                try:
                    parsed.append(_parse_decl(head_kw, d))
                except StError as exc:
                    dm = re.match(r"\s*(\w+)", d)
                    raise with_line(exc, decl_lines.get(dm.group(1).upper() if dm else "",
                                                         pou_line)) from None
            blk.items = parsed
        from blark import transform as tf

        body_at = rest_at + pos
        stmts, stmt_lines = [], {}
        for off, text_ in _split_statements(body):
            line = line_at(clean, body_at + off)
            try:
                st_ = _parse_statement(text_)
            except StError as exc:
                raise with_line(exc, line) from None
            stmts.append(st_)
            stmt_lines[id(st_)] = line
        decl.body = tf.StatementList(statements=stmts)
        kind = {"FUNCTION_BLOCK": "function_block", "FUNCTION": "function",
                "PROGRAM": "program"}[kind_kw]
        pous.append(ParsedPou(decl, kind, name, arrays, pou_line, stmt_lines, decl_lines))
    tail = _POU_RE.sub("", clean).strip()
    if tail:
        raise StParseError(f"text outside any POU: {tail[:200]!r}")
    return pous
