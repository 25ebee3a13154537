import csv
import math

import numpy as np

from torchskin.io import csv_cell, csv_text, markdown_table, write_csv


def test_csv_text_puts_columns_first_then_every_key_in_order_of_appearance():
    text = csv_text([{"b": 1, "a": 2}, {"c": 3}], ["a"])
    assert text == "a,b,c\n2,1,\n,,3\n"


def test_csv_text_cells_line_ends_and_header_are_the_callers():
    rows = [{0: 0.123456789, 1: None, 2: np.float32(2.5)}, {0: math.nan, 1: True, 2: "x"}]
    text = csv_text(rows, cell=csv_cell, line_end="\r\n", header=["p", "q", "p"])
    assert text == "p,q,p\r\n0.123457,,2.5\r\nnan,True,x\r\n"
    assert csv_text(rows[:1]) == "0,1,2\n0.123456789,,2.5\n"          # the csv module's own text by default


def test_write_csv_writes_atomically_and_reads_back(tmp_path):
    path = write_csv(tmp_path / "t.csv", [{"a": 1.0, "b": "x,y"}], cell=csv_cell)
    with open(path, newline="") as fh:
        assert list(csv.DictReader(fh)) == [{"a": "1", "b": "x,y"}]
    assert [p.name for p in tmp_path.iterdir()] == ["t.csv"]           # no temporary file left beside it


def test_markdown_table_formats_cells_with_the_callers_function():
    text = markdown_table(["x", "y"], [[0.5, "a"], [2, "b"]], cell=lambda v: f"{v:.2f}" if isinstance(v, float) else str(v))
    assert text == "| x | y |\n|---|---|\n| 0.50 | a |\n| 2 | b |"
    assert markdown_table(["x"], []) == "| x |\n|---|"
