"""Markdown tables as data, so tests of a report check its content, not its prose or spacing."""
import re

_CELL_SPLIT = re.compile(r"(?<!\\)\|")


def table_rows(text):
    """Every row of every pipe table in ``text`` as a list of cell strings (stripped, ``\\|``
    unescaped); header rows included, separator rows (``|---|``) left out."""
    rows = []
    for line in text.splitlines():
        line = line.strip()
        if not (line.startswith("|") and line.endswith("|")) or len(line) < 2:
            continue
        cells = [c.strip().replace(r"\|", "|") for c in _CELL_SPLIT.split(line[1:-1])]
        if all(re.fullmatch(r":?-+:?", c) for c in cells):
            continue
        rows.append(cells)
    return rows


def find_row(text, *first):
    """The first table row of ``text`` whose leading cells equal ``first``; ``None`` if none."""
    for row in table_rows(text):
        if row[:len(first)] == list(first):
            return row
    return None
