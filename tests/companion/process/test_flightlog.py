"""The flight log's one-printf row against its cell-by-cell CSV reference, byte for byte."""

from __future__ import annotations

import math
import random
from pathlib import Path

from companion.process.flightlog import COLUMNS, FlightLog, read_log

SPECIAL_FLOATS = (math.nan, math.inf, -math.inf, 0.0, -0.0, 1e300, -1e-300, 5e-324, 1.0, 0.5, 123456789.0)
SPECIAL_STRINGS = ("mission", "", "a,b", 'say "x"', "line\nbreak", "cr\rhere", "nan", "inf", " padded ")


def _random_row(rng: random.Random) -> dict[str, float | str | bool]:
    row: dict[str, float | str | bool] = {}
    for c in COLUMNS:
        kind = rng.random()
        if kind < 0.1:
            continue  # missing: empty cell
        if kind < 0.2:
            row[c] = rng.choice((True, False))
        elif kind < 0.25:
            row[c] = rng.choice(SPECIAL_STRINGS)
        elif kind < 0.3:
            row[c] = rng.randint(-(10**12), 10**12)  # type: ignore[assignment]
        elif kind < 0.35:
            row[c] = rng.choice(SPECIAL_FLOATS)
        else:
            row[c] = rng.uniform(-1.0, 1.0) * 10.0 ** rng.randint(-12, 12)
    return row


def _finite_mission_row(rng: random.Random) -> dict[str, float | str | bool]:
    row: dict[str, float | str | bool] = {c: rng.gauss(0.0, 3.0) for c in COLUMNS}
    row.update(state="mission", breached=False, saturated=rng.random() < 0.5, deadline_miss=False)
    return row


def _write(tmp_path: Path, name: str, rows: list[dict[str, float | str | bool]], reference: bool) -> bytes:
    path = tmp_path / name
    with FlightLog(path) as log:
        for r in rows:
            (log.row_reference if reference else log.row)(r)
        assert log.rows == len(rows)
    return path.read_bytes()


def test_row_is_the_reference_byte_for_byte(tmp_path: Path) -> None:
    rng = random.Random(7)
    rows = [_random_row(rng) for _ in range(3000)] + [_finite_mission_row(rng) for _ in range(3000)]
    rows.append({})
    rows.append({c: 1.0 for c in COLUMNS})
    assert _write(tmp_path, "fast.csv", rows, False) == _write(tmp_path, "ref.csv", rows, True)


def test_each_row_is_on_disk_once_written(tmp_path: Path) -> None:
    """Line-buffered: a row is in the file as soon as ``row`` returns (the log survives an
    interrupted process), with no close."""
    path = tmp_path / "log.csv"
    log = FlightLog(path)
    rng = random.Random(1)
    for n in range(1, 4):
        log.row(_finite_mission_row(rng))
        assert len(path.read_bytes().splitlines()) == n + 1  # header + rows
    back = read_log(path)
    assert back["state"] == ["mission"] * 3
    log.close()
