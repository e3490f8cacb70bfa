"""Compare what a command printed with what a page shows: words exactly, numbers as numbers.

No two CPUs or BLAS builds print the same last digits of a fitted value, so printed output is read
into words and numbers and compared with tolerances that fit each quantity. Rich tables are read
into cells, a cell's wrapped lines joined and its spaces dropped, so that where rich wraps a cell
and how wide it makes a column (both follow the lengths of the numbers) do not matter. Text
outside tables is compared word by word. Every number may differ by the rounding of its last
printed digit on either side, plus the tolerance of its column (``Tolerance``); an integer in text
(a count, a motor order) must match exactly; words, the column headers, the number of rows and the
order of the rows (a ranking) must match exactly.

A force, torque or acceleration below the model check's resolution (``RESOLUTION_FLOOR``, the
smallest error it thinks worth explaining, far above float32 rounding) is rounding noise: such
values compare equal, and of a table row whose every such number is below it (a fit to noise)
only the columns that name the row and its verdict (``Rules.names``) are compared.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

NUMBER = re.compile(r"[-+]?(?:\d+\.\d*|\.\d+|\d+)(?:[eE][-+]?\d+)?")

RESOLUTION_FLOOR = {"mN": 0.0347, "mNm": 1.4e-5, "m/s^": 1e-3, "rad/s^": 1e-3}
"""sfdeploy.modelcheck's RESOLUTION (1e-3 m/s^2 and rad/s^2) in the units it prints, for a 34.7 g
Crazyflie (force: mass x 1e-3 m/s^2 in mN; torque: inertia 1.4e-5 kg m^2 x 1e-3 rad/s^2 in mN m).
Keys are unit texts as they follow a number in a cell with its spaces dropped ("mN m" -> "mNm")."""


@dataclass(frozen=True)
class Num:
    """A printed number: its value and its text (for the rounding of its last digit)."""

    value: float
    text: str

    @property
    def step(self) -> float:
        """Place value of the last printed digit: 0.0245 -> 1e-4, 2.5e-08 -> 1e-9, 460 -> 1."""
        mantissa, _, exponent = self.text.lower().partition("e")
        decimals = len(mantissa.partition(".")[2])
        return 10.0 ** (int(exponent or 0) - decimals)

    @property
    def is_integer(self) -> bool:
        return not any(c in self.text for c in ".eE")


@dataclass(frozen=True)
class Tolerance:
    """|a - b| <= rel * max(|a|, |b|) + abs, beyond the rounding of both printed values."""

    rel: float = 0.0
    abs: float = 0.0

    def holds(self, a: Num, b: Num) -> bool:
        slack = 0.5 * (a.step + b.step) * (1 + 1e-9)
        return abs(a.value - b.value) <= self.rel * max(abs(a.value), abs(b.value)) + self.abs + slack


Item = str | Num


def items(text: str) -> list[Item]:
    """Words (or the text between numbers) and numbers of ``text``, in order."""
    out: list[Item] = []
    for word in text.split():
        pos = 0
        for m in NUMBER.finditer(word):
            if m.start() > pos:
                out.append(word[pos:m.start()])
            out.append(Num(float(m.group()), m.group()))
            pos = m.end()
        if pos < len(word):
            out.append(word[pos:])
    return out


@dataclass
class Table:
    """A rich table: its header and its rows of cells (each cell's text with spaces dropped, as a header
    may wrap too)."""

    title: str
    header: list[str]
    rows: list[list[str]] = field(default_factory=list)


def _key(text: str) -> str:
    """Text with its spaces dropped (a cell however rich wrapped it; a column name in Rules)."""
    return "".join(text.split())


def _cells(line: str, edges: list[int]) -> list[str]:
    return [line[a + 1:b] for a, b in zip(edges, edges[1:])]


def parse(text: str) -> list[str | Table]:
    """The output as a list of text blocks (str) and tables, in order."""
    lines = text.splitlines()
    out: list[str | Table] = []
    prose: list[str] = []
    i = 0
    while i < len(lines):
        line = lines[i].rstrip()
        if not line.lstrip().startswith("┏"):
            prose.append(line)
            i += 1
            continue
        title = prose.pop().strip() if prose and prose[-1].startswith(" ") else ""
        if prose:
            out.append("\n".join(prose))
            prose = []
        indent = len(line) - len(line.lstrip())
        edges = [k for k, c in enumerate(line) if c in "┏┳┓"]
        header = [""] * (len(edges) - 1)
        table = Table(title, header)
        i += 1
        while i < len(lines) and lines[i][indent:indent + 1] in ("┃", "│"):
            cells = _cells(lines[i], edges)
            if lines[i][indent] == "┃":
                table.header = [h + _key(c) for h, c in zip(table.header, cells)]
            elif cells[0].strip() or not table.rows:
                table.rows.append([_key(c) for c in cells])
            else:  # a wrapped cell goes on: the first column is empty
                table.rows[-1] = [r + _key(c) for r, c in zip(table.rows[-1], cells)]
            i += 1
            while i < len(lines) and lines[i].lstrip()[:1] in ("┡", "└"):
                i += 1
        out.append(table)
    if prose:
        out.append("\n".join(prose))
    return out


@dataclass
class Rules:
    """Tolerances: ``numbers`` for numbers in text and by default in tables, ``columns`` by column header;
    ``names``: the columns that name a table row or give its verdict (all that is compared of a row that
    describes rounding noise, besides its numbers with a resolution floor)."""

    numbers: Tolerance = Tolerance(rel=0.02)
    columns: dict[str, Tolerance] = field(default_factory=dict)
    names: frozenset[str] = frozenset()


def _magnitudes(cell: list[Item]) -> list[float]:
    """The numbers of a cell, without the exponent of its unit (the 2 of m/s^2)."""
    return [abs(x.value) for i, x in enumerate(cell)
            if isinstance(x, Num) and not (i and isinstance(cell[i - 1], str) and cell[i - 1].endswith("^"))]


def _floor(cell: list[Item], row_unit: str) -> float | None:
    """The resolution floor of a cell's quantity: by its own unit, or a bare number's by the row's unit column."""
    floors = [RESOLUTION_FLOOR[x] for x in cell if isinstance(x, str) and x in RESOLUTION_FLOOR]
    if floors:
        return floors[0]
    if len(cell) == 1 and isinstance(cell[0], Num):
        return RESOLUTION_FLOOR.get(row_unit)
    return None


def _compare_row(header: list[str], row_a: list[str], row_b: list[str], rules: Rules, where: str,
                 problems: list[str]) -> None:
    cells_a, cells_b = [items(c) for c in row_a], [items(c) for c in row_b]
    unit_a, unit_b = (dict(zip(header, row)).get("unit", "") for row in (row_a, row_b))
    floors_a, floors_b = [_floor(c, unit_a) for c in cells_a], [_floor(c, unit_b) for c in cells_b]
    floored = [(c, f) for cells, floors in ((cells_a, floors_a), (cells_b, floors_b))
               for c, f in zip(cells, floors) if f is not None]
    # a row of rounding noise on both sides: what was found in it (its regime, a fit to it, on which
    # channel, the fit's p-value) is noise too; it is compared by name and verdict
    noise = bool(floored) and all(v < f for c, f in floored for v in _magnitudes(c))
    names = {_key(n) for n in rules.names}
    columns = {_key(n): t for n, t in rules.columns.items()}
    for column, a, b, fa, fb in zip(header, cells_a, cells_b, floors_a, floors_b):
        if noise and column not in names:
            continue
        tol = columns.get(column, rules.numbers)
        floor = max(fa or 0.0, fb or 0.0)
        _compare_items(a, b, Tolerance(rel=tol.rel, abs=max(tol.abs, floor)), f"{where} column {column!r}", False,
                       problems)


def _compare_items(shown: list[Item], now: list[Item], tol: Tolerance, where: str, exact_integers: bool,
                   problems: list[str]) -> None:
    if len(shown) != len(now) or any(isinstance(a, str) != isinstance(b, str) for a, b in zip(shown, now)):
        problems.append(f"{where}: page {_text(shown)!r}, now {_text(now)!r}")
        return
    for a, b in zip(shown, now):
        if isinstance(a, str):
            ok = a == b
        elif exact_integers and a.is_integer and b.is_integer:
            ok = a.value == b.value
        else:
            ok = tol.holds(a, b)
        if not ok:
            problems.append(f"{where}: page {_text(shown)!r}, now {_text(now)!r} "
                            f"({a.text if isinstance(a, Num) else a} against {b.text if isinstance(b, Num) else b})")
            return


def _text(xs: list[Item]) -> str:
    return " ".join(x.text if isinstance(x, Num) else x for x in xs)


def differences(shown: str, now: str, rules: Rules = Rules()) -> list[str]:
    """Where ``now`` differs from ``shown`` beyond the rules (empty: they agree)."""
    a, b = parse(shown), parse(now)
    kinds = [type(x).__name__ for x in a], [type(x).__name__ for x in b]
    if kinds[0] != kinds[1]:
        return [f"layout: page has {kinds[0]}, now {kinds[1]}"]
    problems: list[str] = []
    for n, (x, y) in enumerate(zip(a, b)):
        if isinstance(x, str):
            _compare_items(items(x), items(y), rules.numbers, f"text block {n + 1}", True, problems)
            continue
        name = f"table {x.title or n + 1!r}"
        if x.header != y.header or len(x.rows) != len(y.rows):
            problems.append(f"{name}: page {x.header} with {len(x.rows)} rows, now {y.header} with {len(y.rows)} rows")
            continue
        for r, (row_a, row_b) in enumerate(zip(x.rows, y.rows)):
            _compare_row(x.header, row_a, row_b, rules, f"{name} row {r + 1}", problems)
    return problems
