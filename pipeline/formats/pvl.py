"""A small reader for PVL, the text format of ISIS cube labels.

It reads what ISIS writes: nested ``Object = X`` ... ``End_Object`` and ``Group = X`` ...
``End_Group`` blocks, ``Keyword = value`` statements, values with a unit (``0.1621 <ms>``),
quoted strings, parenthesised lists, and values wrapped over several lines (inside quotes or
parentheses, or continued by a trailing ``-``, which ISIS uses to split long words). Reading
stops at the top-level ``End`` statement, so whatever follows it (the binary part of an
attached cube) is ignored. Keyword and block names are matched case-insensitively, as PVL
prescribes. Values are kept as text; the caller converts them.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from dataclasses import dataclass, field

from pipeline.errors import LabelError

_KEYWORD = re.compile(r"\^?[A-Za-z][\w\-:.]*")
_UNIT = re.compile(r"(?P<body>.*?)\s*<(?P<unit>[^<>]*)>", re.S)
_BLOCK_ENDS = {"end_object": "object", "end_group": "group"}
_DELIMITERS = re.compile(r'["()]')


@dataclass(frozen=True)
class PvlValue:
    """One keyword's value: a scalar or a list of scalars (text, quotes removed), and its unit."""

    value: str | tuple[str, ...]
    unit: str | None = None


@dataclass
class PvlBlock:
    """An ``Object`` or ``Group`` (kind "object" or "group"; the whole label is kind "root")."""

    kind: str
    name: str
    keywords: dict[str, PvlValue] = field(default_factory=dict)  # keys case-folded
    children: list[PvlBlock] = field(default_factory=list)

    def child(self, name: str) -> PvlBlock | None:
        """The first Object or Group directly inside this block with that name, or None."""
        wanted = name.casefold()
        return next((c for c in self.children if c.name.casefold() == wanted), None)

    def get(self, path: str) -> PvlValue | None:
        """The value at ``"Block/.../Keyword"`` below this block, or None where absent."""
        *blocks, keyword = path.split("/")
        block: PvlBlock | None = self
        for name in blocks:
            block = block.child(name) if block else None
        return block.keywords.get(keyword.casefold()) if block else None


def parse(text: str, source: str) -> PvlBlock:
    """Parse PVL text into its root block; ``source`` (a file name) prefixes every error.

    Raises LabelError naming the source and the line on anything this reader does not
    understand: unbalanced blocks, statements without ``=``, unterminated values.
    """
    stack = [PvlBlock("root", "")]
    for line_no, keyword, raw in _statements(text, source):
        where = f"{source}: line {line_no}"
        if raw is None:
            if keyword.casefold() == "end":
                break
            _close_block(stack, keyword, where)
        elif keyword.casefold() in ("object", "group"):
            block = PvlBlock(keyword.casefold(), _scalar(raw, where))
            stack[-1].children.append(block)
            stack.append(block)
        else:
            _add_keyword(stack[-1], keyword, _value(raw, where), where)
    if len(stack) > 1:
        raise LabelError(f"{source}: {stack[-1].kind} {stack[-1].name!r} is never closed")
    return stack[0]


def _close_block(stack: list[PvlBlock], statement: str, where: str) -> None:
    """Pop the innermost block for an ``End_Object``/``End_Group`` statement."""
    kind = _BLOCK_ENDS.get(statement.casefold())
    if kind is None:
        raise LabelError(f"{where}: cannot read {statement!r} (expected 'Keyword = value')")
    if len(stack) == 1 or stack[-1].kind != kind:
        raise LabelError(f"{where}: {statement} does not close an open {kind}")
    stack.pop()


def _add_keyword(block: PvlBlock, keyword: str, value: PvlValue, where: str) -> None:
    """Store one keyword in its block, rejecting bad names and repeats."""
    if not _KEYWORD.fullmatch(keyword):
        raise LabelError(f"{where}: {keyword!r} is not a keyword name")
    key = keyword.casefold()
    if key in block.keywords:
        raise LabelError(f"{where}: keyword {keyword} appears twice in {block.name or 'the label'}")
    block.keywords[key] = value


def _statements(text: str, source: str) -> Iterator[tuple[int, str, str | None]]:
    """Yield (line number, keyword, value text) per statement; value None for bare words.

    Wrapped values are joined: a trailing ``-`` joins the next line without a space (ISIS
    word splitting), otherwise lines are joined with one space.
    """
    lines = text.splitlines()
    index = 0
    while index < len(lines):
        line_no, line = index + 1, lines[index].strip()
        index += 1
        if not line:
            continue
        keyword, equals, value = line.partition("=")
        if not equals:
            yield line_no, line, None
            continue
        value, index, still_open = _continued(value.strip(), lines, index)
        if still_open:
            raise LabelError(f"{source}: line {line_no}: value of {keyword.strip()} never ends")
        yield line_no, keyword.strip(), value


@dataclass
class _Scan:
    """Quote and bracket state of a value read so far, updated piece by piece (so joining
    a value over many lines takes time linear in its length, even when it never ends)."""

    depth: int = 0
    quoted: bool = False

    def feed(self, piece: str) -> None:
        for char in _DELIMITERS.findall(piece):
            if char == '"':
                self.quoted = not self.quoted
            elif not self.quoted:
                self.depth += 1 if char == "(" else -1

    def is_open(self, parts: list[str]) -> bool:
        """True while the value continues on the next line: empty, open quote or bracket,
        or a trailing ``-``."""
        return not parts or self.quoted or self.depth > 0 or parts[-1].endswith("-")


def _continued(value: str, lines: list[str], index: int) -> tuple[str, int, bool]:
    """The value joined with the lines it continues on, the index of the next line, and
    whether the value is still open at the end of the text."""
    parts, scan = [value] if value else [], _Scan()
    scan.feed(value)
    while scan.is_open(parts) and index < len(lines):
        following = lines[index].strip()
        index += 1
        if parts and parts[-1].endswith("-"):
            parts[-1] = parts[-1][:-1]
            if not parts[-1]:
                parts.pop()
            if following:
                parts.append(following)
        else:
            parts.append(f" {following}")
        scan.feed(following)
    return "".join(parts), index, scan.is_open(parts)


def _value(text: str, where: str) -> PvlValue:
    """Split a value's text into scalar or list and unit."""
    if text.startswith('"'):
        return PvlValue(_scalar(text, where))
    match = _UNIT.fullmatch(text)
    body, unit = (match["body"], match["unit"].strip()) if match else (text, None)
    if body.startswith("("):
        if not body.endswith(")"):
            raise LabelError(f"{where}: list {text!r} does not end with ')'")
        items = _split_list(body[1:-1])
        return PvlValue(tuple(_scalar(item, where) for item in items), unit)
    return PvlValue(_scalar(body, where), unit)


def _split_list(inner: str) -> list[str]:
    """Split the inside of a parenthesised list at the commas outside quotes."""
    items, current, quoted = [], "", False
    for char in inner:
        if char == '"':
            quoted = not quoted
        if char == "," and not quoted:
            items.append(current)
            current = ""
        else:
            current += char
    return [*items, current] if inner.strip() else []


def _scalar(text: str, where: str) -> str:
    """One scalar's text, with surrounding quotes removed."""
    text = text.strip()
    if text.startswith('"'):
        if len(text) < 2 or not text.endswith('"'):
            raise LabelError(f"{where}: unterminated quoted string {text!r}")
        return text[1:-1]
    if not text or any(c in text for c in '"()<>'):
        raise LabelError(f"{where}: cannot read value {text!r}")
    return text
