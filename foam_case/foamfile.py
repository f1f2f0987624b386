"""Read and write OpenFOAM files (dictionaries, fields, polyMesh lists), ascii and binary.

The model is deliberately small:

- a file is a :class:`FoamHeader` plus a body; the body is a ``dict`` (dictionary files,
  fields) or a numpy array / :class:`FaceList` (the top-level lists of ``polyMesh``);
- inside dictionaries, Python values map to OpenFOAM entries as follows:

  ============================  ===============================================
  Python                        OpenFOAM
  ============================  ===============================================
  ``dict``                      sub-dictionary ``{ ... }``
  ``int``, ``float``, ``bool``  number, ``true``/``false``
  ``str``                       word (written verbatim; quote it yourself)
  ``list``                      list ``( ... )``
  ``tuple``                     several tokens in one entry (``Gauss linear``)
  :class:`Dimensions`           ``[0 2 -2 0 0 0 0]``
  :class:`Uniform`              ``uniform <value>``
  ``numpy.ndarray``             ``nonuniform List<scalar|vector> N(...)``
  ============================  ===============================================

Binary files hold contiguous lists as OpenFOAM writes them: ``N(`` then raw
little-endian data then ``)``. The element type of a binary list is known from the
context: the ``List<type>`` word before it, or the header class for top-level lists.
"""

from __future__ import annotations

import logging
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

__all__ = [
    "Dimensions",
    "FaceList",
    "FoamFile",
    "FoamHeader",
    "FoamParseError",
    "Uniform",
    "parse_foam",
    "read_foam",
    "render_foam",
    "write_foam",
]

log = logging.getLogger(__name__)

Format = Literal["ascii", "binary"]
_BANNER = (
    "/*--------------------------------*- C++ -*----------------------------------*\\\n"
    "  File written by macfsi.foam_case\n"
    "\\*---------------------------------------------------------------------------*/\n"
)
_SEPARATOR = "// * * * * * * * * * * * * * * * * * * * * * * * * * * * * * * * * * * * * * //\n"
_ARCH = '"LSB;label=32;scalar=64"'
_PUNCT = b"{}()[];"
_WHITESPACE = b" \t\r\n\f\v"
_NUMBER = re.compile(rb"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")
_INT = re.compile(rb"[-+]?\d+")
# Width of one element of a contiguous list, by element type.
_COMPONENTS = {"scalar": 1, "vector": 3, "symmTensor": 6, "tensor": 9, "label": 1}
# Element type of a top-level list, by header class.
_CLASS_ELEMENT = {
    "vectorField": "vector",
    "scalarField": "scalar",
    "labelList": "label",
    "labelField": "label",
}


class FoamParseError(ValueError):
    """Raised when a file is not valid OpenFOAM syntax (names the file and offset)."""


@dataclass(frozen=True)
class Dimensions:
    """Dimension set ``[kg m s K mol A cd]`` exponents."""

    exponents: tuple[float, ...]

    def __post_init__(self) -> None:
        if len(self.exponents) not in (5, 7):
            raise ValueError(f"Dimensions.exponents: need 5 or 7 exponents, got {self.exponents}")


@dataclass(frozen=True)
class Uniform:
    """A ``uniform`` field value: a scalar or a vector (tuple)."""

    value: float | tuple[float, ...]


@dataclass(frozen=True, eq=False)
class FaceList:
    """Polygonal faces in compact form: face ``i`` is ``labels[offsets[i]:offsets[i+1]]``."""

    offsets: np.ndarray
    labels: np.ndarray

    @classmethod
    def from_quads(cls, quads: np.ndarray) -> FaceList:
        quads = np.asarray(quads, dtype=np.int64)
        return cls(np.arange(0, 4 * len(quads) + 1, 4, dtype=np.int64), quads.ravel())

    def __len__(self) -> int:
        return len(self.offsets) - 1

    def sizes(self) -> np.ndarray:
        return np.diff(self.offsets)

    def as_quads(self) -> np.ndarray:
        """(F, 4) array; raises ``ValueError`` if any face is not a quad."""
        if not np.all(self.sizes() == 4):
            raise ValueError("FaceList.as_quads: not every face has 4 points")
        return self.labels.reshape(-1, 4)


@dataclass(frozen=True)
class FoamHeader:
    """The ``FoamFile`` header. ``cls`` is the OpenFOAM class (``volScalarField`` ...)."""

    cls: str
    object: str
    location: str | None = None
    format: Format = "ascii"
    extra: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.format not in ("ascii", "binary"):
            raise ValueError(f"FoamHeader.format: 'ascii' or 'binary', got {self.format!r}")


Body = dict | np.ndarray | FaceList


@dataclass(frozen=True, eq=False)
class FoamFile:
    """A parsed file: header and body."""

    header: FoamHeader
    body: Body


# --------------------------------------------------------------------------- writing


def _fmt_number(x: float | int) -> str:
    if isinstance(x, (bool, np.bool_)):
        return "true" if x else "false"
    if isinstance(x, (int, np.integer)):
        return str(int(x))
    return repr(float(x))  # shortest repr that round-trips exactly


def _element_type(arr: np.ndarray) -> str:
    if arr.ndim == 1:
        return "label" if np.issubdtype(arr.dtype, np.integer) else "scalar"
    width = arr.shape[1]
    for name, n in _COMPONENTS.items():
        if n == width and name not in ("scalar", "label"):
            return name
    raise ValueError(f"array of shape {arr.shape}: no OpenFOAM element type with {width} components")


def _ascii_rows(arr: np.ndarray) -> str:
    if arr.ndim == 1 and np.issubdtype(arr.dtype, np.integer):
        return "\n".join(map(str, arr.tolist()))
    # one formatting call for the whole array: %.17g round-trips every double
    fmt = "%.17g" if arr.ndim == 1 else "(" + " ".join(["%.17g"] * arr.shape[1]) + ")"
    return ((fmt + "\n") * len(arr) % tuple(arr.ravel().tolist()))[:-1] if len(arr) else ""


def _list_bytes(arr: np.ndarray, binary: bool) -> bytes:
    """``N(...)`` for a contiguous list, ascii or raw binary."""
    arr = np.asarray(arr)
    if binary:
        dtype = "<i4" if np.issubdtype(arr.dtype, np.integer) else "<f8"
        raw = np.ascontiguousarray(arr, dtype=dtype).tobytes()
        return b"%d\n(" % len(arr) + raw + b")"
    return f"{len(arr)}\n(\n{_ascii_rows(arr)}\n)".encode()


def _value_bytes(value: Any, binary: bool, indent: int) -> bytes:
    if isinstance(value, dict):
        return b"\n" + _dict_bytes(value, binary, indent)
    if isinstance(value, np.ndarray):
        arr = value if value.ndim == 1 or value.shape[1] != 1 else value[:, 0]
        kind = _element_type(arr)
        return f"nonuniform List<{kind}> ".encode() + _list_bytes(arr, binary)
    if isinstance(value, Uniform):
        return b"uniform " + _value_bytes(value.value, binary, indent)
    if isinstance(value, Dimensions):
        return ("[" + " ".join(_fmt_number(e) for e in value.exponents) + "]").encode()
    if isinstance(value, tuple):
        if value and all(isinstance(v, (int, float, np.number)) for v in value):
            return ("(" + " ".join(_fmt_number(v) for v in value) + ")").encode()
        return b" ".join(_value_bytes(v, binary, indent) for v in value)
    if isinstance(value, list):
        return b"(" + b" ".join(_value_bytes(v, binary, indent) for v in value) + b")"
    if isinstance(value, str):
        return value.encode()
    if isinstance(value, (int, float, bool, np.number, np.bool_)):
        return _fmt_number(value).encode()
    raise TypeError(f"cannot write {type(value).__name__} as an OpenFOAM value: {value!r}")


def _dict_bytes(d: dict, binary: bool, indent: int) -> bytes:
    pad = b"    " * indent
    out = [pad + b"{\n"]
    out.append(_entries_bytes(d, binary, indent + 1))
    out.append(pad + b"}")
    return b"".join(out)


def _entries_bytes(d: dict, binary: bool, indent: int) -> bytes:
    pad = b"    " * indent
    out = []
    for key, value in d.items():
        if key.startswith("#"):  # directive: no semicolon
            out.append(pad + key.encode() + b" " + _value_bytes(value, binary, indent) + b"\n")
        elif isinstance(value, dict):
            out.append(pad + key.encode() + _value_bytes(value, binary, indent) + b"\n")
        else:
            out.append(pad + key.encode().ljust(16) + b" " + _value_bytes(value, binary, indent) + b";\n")
    return b"".join(out)


def _header_bytes(header: FoamHeader) -> bytes:
    entries: dict[str, Any] = {"version": 2.0, "format": header.format, "class": header.cls}
    if header.format == "binary":
        entries["arch"] = _ARCH
    if header.location is not None:
        entries["location"] = f'"{header.location}"'
    entries["object"] = header.object
    entries.update(header.extra)
    return _BANNER.encode() + b"FoamFile\n" + _dict_bytes(entries, False, 0) + b"\n" + _SEPARATOR.encode()


def render_foam(header: FoamHeader, body: Body) -> bytes:
    """Bytes of a complete OpenFOAM file (header, body, end marker)."""
    binary = header.format == "binary"
    if isinstance(body, dict) and header.cls == "polyBoundaryMesh":
        patches = b"".join(
            name.encode() + b"\n" + _dict_bytes(p, False, 0) + b"\n" for name, p in body.items()
        )
        text = b"\n%d\n(\n" % len(body) + patches + b")"
    elif isinstance(body, dict):
        text = b"\n" + _entries_bytes(body, binary, 0)
    elif isinstance(body, FaceList):
        if binary:  # faceCompactList: offsets then flat labels
            text = b"\n" + _list_bytes(body.offsets, True) + b"\n" + _list_bytes(body.labels, True)
        else:  # faceList: N(a b c ...) per face
            faces = "\n".join(
                f"{len(f)}(" + " ".join(map(str, f)) + ")" for f in np.split(body.labels, body.offsets[1:-1])
            )
            text = f"\n{len(body)}\n(\n{faces}\n)".encode()
    elif isinstance(body, np.ndarray):
        text = b"\n" + _list_bytes(body, binary)
    else:
        raise TypeError(f"render_foam: body must be dict, ndarray or FaceList, got {type(body).__name__}")
    return _header_bytes(header) + text + b"\n\n" + b"// " + b"*" * 73 + b" //\n"


def write_foam(path: str | Path, header: FoamHeader, body: Body) -> Path:
    """Write an OpenFOAM file atomically (temporary file then rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_bytes(render_foam(header, body))
    tmp.replace(path)
    return path


# --------------------------------------------------------------------------- reading


class _Parser:
    """Recursive-descent parser over the raw bytes of one file."""

    def __init__(self, data: bytes, name: str = "<bytes>") -> None:
        self.data = data
        self.pos = 0
        self.name = name
        self.binary = False
        self.label_dtype = np.dtype("<i4")
        self.scalar_dtype = np.dtype("<f8")

    # -- low level
    def error(self, msg: str) -> FoamParseError:
        line = self.data.count(b"\n", 0, self.pos) + 1
        return FoamParseError(f"{self.name}: line {line}: {msg}")

    def skip(self) -> None:
        data, n = self.data, len(self.data)
        while self.pos < n:
            c = data[self.pos : self.pos + 1]
            if c in _WHITESPACE and c:
                self.pos += 1
            elif data.startswith(b"//", self.pos):
                end = data.find(b"\n", self.pos)
                self.pos = n if end < 0 else end + 1
            elif data.startswith(b"/*", self.pos):
                end = data.find(b"*/", self.pos + 2)
                if end < 0:
                    raise self.error("unterminated /* comment")
                self.pos = end + 2
            else:
                return

    def peek(self) -> bytes:
        self.skip()
        return self.data[self.pos : self.pos + 1]

    def expect(self, char: bytes) -> None:
        if self.peek() != char:
            raise self.error(f"expected {char.decode()!r}, found {self.data[self.pos : self.pos + 20]!r}")
        self.pos += 1

    def word(self) -> str:
        """A word; balanced parentheses belong to it (``div(phi,U)``)."""
        self.skip()
        data, start, depth = self.data, self.pos, 0
        if data[start : start + 1] == b'"':
            end = data.find(b'"', start + 1)
            while end > 0 and data[end - 1 : end] == b"\\":
                end = data.find(b'"', end + 1)
            if end < 0:
                raise self.error("unterminated string")
            self.pos = end + 1
            return data[start : end + 1].decode()
        pos = start
        while pos < len(data):
            c = data[pos : pos + 1]
            if c in _WHITESPACE or c in b'{};[]"':
                break
            if c == b"(":
                depth += 1
            elif c == b")":
                if depth == 0:
                    break
                depth -= 1
            pos += 1
        if pos == start:
            raise self.error(f"expected a word, found {data[start : start + 20]!r}")
        self.pos = pos
        return data[start:pos].decode()

    # -- values
    def number_or_word(self) -> Any:
        self.skip()
        m = _NUMBER.match(self.data, self.pos)
        if m:
            end = m.end()
            nxt = self.data[end : end + 1]
            if nxt == b"" or nxt in _WHITESPACE or nxt in _PUNCT:
                self.pos = end
                text = m.group()
                return int(text) if _INT.fullmatch(text) else float(text)
        w = self.word()
        return {"true": True, "false": False, "on": True, "off": False, "yes": True, "no": False}.get(w, w)

    def typed_list(self, kind: str) -> np.ndarray:
        """``N(...)`` or ``N{v}`` or ``(...)`` of contiguous elements of ``kind``."""
        width = _COMPONENTS[kind]
        self.skip()
        m = _INT.match(self.data, self.pos)
        count = None
        if m:
            count = int(m.group())
            self.pos = m.end()
            if self.peek() == b"{":  # uniform list shorthand N{value}
                self.pos += 1
                value = self.value_item()
                self.expect(b"}")
                dtype = np.int64 if kind == "label" else np.float64
                shape = (count,) if width == 1 else (count, width)
                return np.broadcast_to(np.asarray(value, dtype=dtype), shape).copy()
        self.expect(b"(")
        if self.binary and count is not None:
            dtype = self.label_dtype if kind == "label" else self.scalar_dtype
            nbytes = count * width * dtype.itemsize
            raw = self.data[self.pos : self.pos + nbytes]
            if len(raw) != nbytes:
                raise self.error(f"binary list of {count} {kind}: file too short")
            self.pos += nbytes
            self.expect(b")")
            arr = np.frombuffer(raw, dtype=dtype).astype(np.int64 if kind == "label" else np.float64)
        else:
            end = self._list_end(self.pos, count if width > 1 else 0)
            body = self.data[self.pos : end].replace(b"(", b" ").replace(b")", b" ")
            self.pos = end + 1
            dtype = np.int64 if kind == "label" else np.float64
            arr = np.array(body.split(), dtype=dtype)
        arr = arr.reshape(-1, width) if width > 1 else arr
        if count is not None and len(arr) != count:
            raise self.error(f"list says {count} elements, holds {len(arr)}")
        return arr

    def _list_end(self, start: int, inner: int | None) -> int:
        """Offset of the ``)`` closing a list whose body starts at ``start``.

        ``inner`` is the number of parenthesised elements (known from the count) or None;
        with a count the closing one is found vectorised, not by walking the text.
        """
        if inner is None:
            return self._matching_paren(start - 1)
        closes = np.flatnonzero(np.frombuffer(self.data, np.uint8, offset=start) == ord(")"))
        if len(closes) <= inner:
            raise self.error("unterminated list")
        return start + int(closes[inner])

    def _matching_paren(self, open_pos: int) -> int:
        depth, pos, data = 0, open_pos, self.data
        while True:
            nxt_open = data.find(b"(", pos)
            nxt_close = data.find(b")", pos)
            if nxt_close < 0:
                raise self.error("unbalanced parentheses")
            if 0 <= nxt_open < nxt_close:
                depth += 1
                pos = nxt_open + 1
            else:
                depth -= 1
                pos = nxt_close + 1
                if depth == 0:
                    return nxt_close

    def plain_list(self) -> list:
        self.expect(b"(")
        items = []
        while self.peek() != b")":
            if self.peek() == b"":
                raise self.error("unterminated list")
            items.append(self.value_item())
        self.pos += 1
        return items

    def value_item(self) -> Any:
        c = self.peek()
        if c == b"(":
            return self.plain_list()
        if c == b"{":
            return self.dictionary()
        if c == b"[":
            self.pos += 1
            exps = []
            while self.peek() != b"]":
                exps.append(self.number_or_word())
            self.pos += 1
            return Dimensions(tuple(exps))
        item = self.number_or_word()
        if isinstance(item, int) and self.peek() in (b"(", b"{"):
            # counted list "N(...)": the count is redundant in ascii
            if self.peek() == b"{":
                self.pos += 1
                v = self.value_item()
                self.expect(b"}")
                return [v] * item
            items = self.plain_list()
            if len(items) != item:
                raise self.error(f"list says {item} elements, holds {len(items)}")
            return items
        return item

    def entry_value(self) -> Any:
        """Tokens up to ``;``; ``uniform``/``nonuniform`` get their own types."""
        items: list[Any] = []
        while True:
            c = self.peek()
            if c == b";":
                self.pos += 1
                break
            if c in (b"", b"}"):
                raise self.error("entry not terminated by ';'")
            if items and items[-1] == "nonuniform":
                kind = self.word()
                m = re.fullmatch(r"List<(\w+)>", kind)
                if not m or m.group(1) not in _COMPONENTS:
                    raise self.error(f"unsupported nonuniform type {kind!r}")
                items[-1] = self.typed_list(m.group(1))
                continue
            item = self.value_item()
            if items and items[-1] == "uniform":
                items[-1] = Uniform(tuple(item) if isinstance(item, list) else item)
                continue
            items.append(item)
        if len(items) == 1:
            return items[0]
        return tuple(items)

    def entries(self, closing: bytes) -> dict:
        d: dict[str, Any] = {}
        while True:
            c = self.peek()
            if c == closing:
                return d
            if c == b"":
                raise self.error("unexpected end of file inside a dictionary")
            key = self.word()
            if key.startswith("#"):
                d[key] = self.word()
                continue
            if self.peek() == b"{":
                d[key] = self.dictionary()
            else:
                d[key] = self.entry_value()

    def dictionary(self) -> dict:
        self.expect(b"{")
        d = self.entries(b"}")
        self.pos += 1
        return d


def _header_from_dict(d: dict) -> FoamHeader:
    known = {"version", "format", "class", "location", "object", "arch"}
    location = d.get("location")
    return FoamHeader(
        cls=str(d.get("class", "dictionary")),
        object=str(d.get("object", "")),
        location=location.strip('"') if isinstance(location, str) else location,
        format=d.get("format", "ascii"),
        extra={k: v for k, v in d.items() if k not in known},
    )


def parse_foam(data: bytes, name: str = "<bytes>") -> FoamFile:
    """Parse the bytes of an OpenFOAM file (header optional: then a dictionary in ascii)."""
    p = _Parser(data, name)
    header = FoamHeader(cls="dictionary", object="")
    p.skip()
    if data.startswith(b"FoamFile", p.pos):
        p.word()
        hdict = p.dictionary()
        header = _header_from_dict(hdict)
        p.binary = header.format == "binary"
        arch = str(hdict.get("arch", ""))
        if "label=64" in arch:
            p.label_dtype = np.dtype("<i8")
        if "scalar=32" in arch:
            p.scalar_dtype = np.dtype("<f4")
    if header.cls in ("faceCompactList", "faceList"):
        body: Body = _read_faces(p, header.cls)
    elif header.cls in _CLASS_ELEMENT:
        body = p.typed_list(_CLASS_ELEMENT[header.cls])
    elif header.cls == "polyBoundaryMesh":
        body = _read_boundary(p)
    else:
        body = p.entries(b"")
    return FoamFile(header, body)


def _read_faces(p: _Parser, cls: str) -> FaceList:
    if cls == "faceCompactList":
        offsets = p.typed_list("label")
        labels = p.typed_list("label")
        return FaceList(offsets, labels)
    # faceList: N( n(a b ..) n(a b ..) ... )
    p.skip()
    m = _INT.match(p.data, p.pos)
    if m:
        p.pos = m.end()
    p.expect(b"(")
    end = p._matching_paren(p.pos - 1)
    tokens = np.array(p.data[p.pos : end].replace(b"(", b" ").replace(b")", b" ").split(), dtype=np.int64)
    p.pos = end + 1
    if len(tokens) and np.all(tokens[::5] == 4) and len(tokens) % 5 == 0:  # all quads: fast path
        return FaceList.from_quads(tokens.reshape(-1, 5)[:, 1:])
    sizes, labels, i = [], [], 0
    while i < len(tokens):
        n = int(tokens[i])
        sizes.append(n)
        labels.append(tokens[i + 1 : i + 1 + n])
        i += n + 1
    offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
    return FaceList(offsets, np.concatenate(labels) if labels else np.zeros(0, np.int64))


def _read_boundary(p: _Parser) -> dict:
    """polyBoundaryMesh: ``N ( name {..} ... )`` -> ordered dict name -> patch dict."""
    p.skip()
    m = _INT.match(p.data, p.pos)
    if m:
        p.pos = m.end()
    p.expect(b"(")
    patches: dict[str, dict] = {}
    while p.peek() != b")":
        name = p.word()
        patches[name] = p.dictionary()
    p.pos += 1
    if m and len(patches) != int(m.group()):
        raise p.error(f"boundary says {m.group().decode()} patches, holds {len(patches)}")
    return patches


def read_foam(path: str | Path) -> FoamFile:
    """Read an OpenFOAM file (ascii or binary)."""
    path = Path(path)
    return parse_foam(path.read_bytes(), str(path))
