#!/usr/bin/env python3
"""An independent check of a study export (docs/exports.md) with PyPI's `pyarrow`.

Reads the Parquet file `tuohy export --cohort` wrote with Arrow's own reader (not our Rust
code) and checks it against the table the store holds, as the gateway's test `round_trip_files`
dumped it to JSON: the columns in order with their Parquet types (INT64, DOUBLE, BOOLEAN, UTF-8,
a UTC timestamp in microseconds), zstd compression, every row, and every cell's value (numbers
exactly, nulls as nulls). The CSV file is read back with Python's csv module and checked against
the same values. Exit code 1 with a sentence on the first difference.

Usage: check-export.py EXPECTED.json FILE.parquet FILE.csv
"""

import csv
import json
import sys
from datetime import timezone

import pyarrow as pa
import pyarrow.parquet as pq

TYPES = {
    "int": pa.int64(),
    "float": pa.float64(),
    "bool": pa.bool_(),
    "string": pa.string(),
    "timestamp": pa.timestamp("us", tz="UTC"),
}


def fail(message):
    print(f"check-export: {message}", file=sys.stderr)
    sys.exit(1)


def iso(t):
    """A timestamp as the export writes it: UTC ISO 8601 to the microsecond."""
    return t.astimezone(timezone.utc).strftime("%Y-%m-%dT%H:%M:%S.%fZ")


def from_csv(cell, kind):
    if cell == "":
        return None
    if kind == "int":
        return int(cell)
    if kind == "float":
        return float(cell)
    if kind == "bool":
        if cell not in ("true", "false"):
            fail(f"CSV boolean `{cell}` is not true or false")
        return cell == "true"
    return cell


def main():
    if len(sys.argv) != 4:
        fail("usage: check-export.py EXPECTED.json FILE.parquet FILE.csv")
    with open(sys.argv[1], encoding="utf-8") as f:
        expected = json.load(f)
    columns = expected["columns"]
    rows = expected["rows"]
    names = [c["name"] for c in columns]
    if not rows:
        fail("the expected table is empty: the round trip would check nothing")

    pf = pq.ParquetFile(sys.argv[2])
    table = pf.read()
    if table.schema.names != names:
        fail(f"Parquet columns {table.schema.names} are not {names}")
    for c in columns:
        got = table.schema.field(c["name"]).type
        if got != TYPES[c["kind"]]:
            fail(f"column {c['name']} is {got} in Parquet, not {TYPES[c['kind']]} ({c['kind']})")
    if table.num_rows != len(rows):
        fail(f"the Parquet file has {table.num_rows} rows, the store {len(rows)}")
    meta = pf.metadata
    for g in range(meta.num_row_groups):
        for i in range(meta.num_columns):
            codec = meta.row_group(g).column(i).compression
            if codec != "ZSTD":
                fail(f"column {names[i]} is compressed with {codec}, not ZSTD")
    parquet_cols = {n: table.column(n).to_pylist() for n in names}
    for r, row in enumerate(rows):
        for c, want in zip(columns, row):
            got = parquet_cols[c["name"]][r]
            if got is not None and c["kind"] == "timestamp":
                got = iso(got)
            if got != want or type(got) is not type(want) and not (
                c["kind"] == "float" and isinstance(want, int) and isinstance(got, float)
            ):
                fail(f"Parquet row {r} (session {row[0]}), {c['name']}: {got!r}, the store has {want!r}")

    with open(sys.argv[3], newline="", encoding="utf-8") as f:
        read = list(csv.reader(f))
    if read[0] != names:
        fail(f"the CSV header {read[0]} is not {names}")
    if len(read) - 1 != len(rows):
        fail(f"the CSV has {len(read) - 1} rows, the store {len(rows)}")
    for r, (line, row) in enumerate(zip(read[1:], rows)):
        if len(line) != len(columns):
            fail(f"CSV row {r} has {len(line)} fields, not {len(columns)}")
        for c, cell, want in zip(columns, line, row):
            got = from_csv(cell, c["kind"])
            if got != want:
                fail(f"CSV row {r} (session {row[0]}), {c['name']}: {got!r}, the store has {want!r}")

    nulls = sum(v is None for row in rows for v in row)
    print(
        f"check-export: {len(rows)} rows x {len(names)} columns read back by pyarrow "
        f"{pa.__version__} and csv match the store ({nulls} nulls)"
    )


if __name__ == "__main__":
    main()
