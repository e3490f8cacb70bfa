"""tests/printed.py: printed output compared as words and numbers (what the tutorial test relies on)."""

import io

from printed import Num, Rules, Tolerance, differences, items, parse
from rich.console import Console
from rich.table import Table

ROWS = [["1", "rotor_drag", "k_d = 1.738e-06 ± 4.3e-08", "10.2 → 5.12 mN", "1.4e-102", "yes"],
        ["2", "linear_drag", "c = 0.0142 ± 0.00066", "10.2 → 9.1 mN", "3.0e-01", "no"]]
RULES = Rules(columns={"p": Tolerance(abs=1e-3)}, names=frozenset({"#", "effect", "sig."}))


def render(rows: list[list[str]], width: int = 120, prose: str = "log motor 4, 3, 2, 1; attitude error 110.22 deg") -> str:
    """The rows as the CLI prints them: a rich table (wrapped to ``width``) and a line of text."""
    console = Console(file=io.StringIO(), width=width)
    table = Table(title="Candidates")
    for name in ("#", "effect", "fitted (± 1σ)", "held-out", "p", "sig."):
        table.add_column(name, overflow="fold")  # as the CLI's tables
    for row in rows:
        table.add_row(*row)
    console.print(table)
    console.print(prose)
    return console.file.getvalue()


def changed(row: int, column: int, text: str) -> list[list[str]]:
    rows = [list(r) for r in ROWS]
    rows[row][column] = text
    return rows


TABLE = render(ROWS)


def test_words_numbers_and_their_last_digit():
    assert items("k_f = 2.02e-08, (file -0.8%):") == ["k_f", "=", Num(2.02e-08, "2.02e-08"), ",", "(file",
                                                      Num(-0.8, "-0.8"), "%):"]
    assert Num(0.0245, "0.0245").step == 1e-4 and Num(2.5e-08, "2.5e-08").step == 1e-9 and Num(460, "460").step == 1
    tables = [x for x in parse(TABLE) if not isinstance(x, str)]
    assert len(tables) == 1 and tables[0].title == "Candidates" and len(tables[0].rows) == 2
    assert tables[0].rows[0][2] == "k_d=1.738e-06±4.3e-08"  # the wrapped cell joined


def test_same_output_and_a_rewrapped_cell_agree():
    assert differences(TABLE, TABLE, RULES) == []
    narrow = render(ROWS, width=50)
    assert narrow.count("\n") > TABLE.count("\n")  # cells wrapped, and a long number folded
    assert differences(TABLE, narrow, RULES) == []


def test_numbers_within_their_tolerance_agree():
    now = render(changed(0, 2, "k_d = 1.745e-06 ± 4.3e-08"), prose="log motor 4, 3, 2, 1; attitude error 111.5 deg")
    assert differences(TABLE, now, RULES) == []
    assert differences(TABLE, render(changed(0, 4, "3e-99")), RULES) == []  # a p-value near 0


def test_each_kind_of_change_is_caught():
    cases = [
        changed(0, 2, "k_d = 1.812e-06 ± 4.3e-08"),  # a fitted value 4 % off
        changed(0, 3, "10.2 → 6.12 mN"),  # a residual
        changed(1, 4, "2.0e-01"),  # a p-value away from 0
        changed(0, 5, "no"),  # the verdict
        changed(0, 1, "rotor_dreg"),  # a word
        ROWS[::-1],  # the ranking
        ROWS[:1],  # a row fewer
    ]
    for rows in cases:
        assert differences(TABLE, render(rows), RULES), rows
    assert differences(TABLE, render(ROWS, prose="log motor 3, 4, 2, 1; attitude error 110.22 deg"), RULES)  # an order


def test_a_row_of_rounding_noise_is_compared_by_name_and_verdict():
    # residuals below the resolution (0.0347 mN): the fit, its channel and p-value are noise
    noise = render(changed(1, 3, "4e-07 → 3.1e-07 mN"))
    other_noise = render(changed(1, 3, "2e-06 → 1.9e-06 mN")[:1] + [["2", "linear_drag", "c = 0.0999 ± 0.1",
                                                                     "2e-06 → 1.9e-06 mN", "9.0e-01", "no"]])
    assert differences(noise, other_noise, RULES) == []
    assert differences(noise, render(changed(1, 5, "yes")), RULES)
    assert differences(noise, TABLE, RULES)  # above the resolution on one side: not noise
