"""The flight log: one CSV row per control cycle, written as it happens.

The file is line-buffered, so every completed row is on disk when the process is
interrupted (Ctrl-C, SIGTERM; even SIGKILL loses at most the row being written).
Columns are ``COLUMNS``: times (s), state name, attitude (rad), body rates (rad/s), NED
position (m) and velocity (m/s), references, errors (rad, rad/s), wrench (N, N·m), rotor
and wheel speeds (rad/s), RBF outputs (rad/s²), AISMBC gain (rad/s²) and flags.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import IO, Any

from companion.control.flight import FlightOutput, VehicleState
from companion.control.position import PositionReference

COLUMNS: tuple[str, ...] = (
    "t_s",
    "autopilot_time_s",
    "state",
    "roll",
    "pitch",
    "yaw",
    "p",
    "q",
    "r",
    "x",
    "y",
    "vx",
    "vy",
    "x_ref",
    "y_ref",
    "roll_ref",
    "pitch_ref",
    "yaw_ref",
    "yaw_rate_ref",
    "roll_err",
    "pitch_err",
    "yaw_err",
    "yaw_rate_err",
    "u1_n",
    "tau_roll_nm",
    "tau_pitch_nm",
    "tau_yaw_nm",
    "w1",
    "w2",
    "w3",
    "w4",
    "wl",
    "wr",
    "wl_meas",
    "wr_meas",
    "eta_roll",
    "eta_pitch",
    "eta_yaw",
    "gain_yaw",
    "breached",
    "saturated",
    "deadline_miss",
    "compute_us",
)


_EMPTY: tuple[str, ...] = ("",) * len(COLUMNS)
_CELL_FORMAT = {float: "%.7g", bool: "%d", int: "%d", str: "%s"}
"""printf codes that write a cell as :meth:`FlightLog.row_reference` does: ``%.7g`` is the
formatter of ``f"{v:.7g}"``, ``%d`` of a bool is ``int(v)``, an int and a str go as they are."""


class FlightLog:
    """CSV writer with a fixed header; ``row`` takes the columns by name (missing = empty)."""

    def __init__(self, path: Path | str) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file: IO[str] | None = open(self.path, "w", newline="", buffering=1)  # noqa: SIM115 (closed in close())
        self._writer = csv.writer(self._file)
        self._writer.writerow(COLUMNS)
        self.rows = 0
        self._formats: dict[tuple[type, ...], str | None] = {}
        """Per tuple of cell types: one printf format for the whole line (None: a type
        without a code, written by :meth:`row_reference`)."""

    def row(self, values: dict[str, float | str | bool]) -> None:
        """Write one row; the line is that of :meth:`row_reference` (tested byte for byte),
        built with one printf of the whole line when it can be: the line is checked to hold
        no non-finite number (``nan``, ``inf``) and nothing the CSV writer would quote
        (exactly one comma per column boundary, no quote or line break), else the reference
        writes it."""
        if self._file is None:
            return
        cells = tuple(map(values.get, COLUMNS, _EMPTY))
        kinds = tuple(map(type, cells))
        fmt = self._formats.get(kinds, "")
        if fmt == "":
            codes = [_CELL_FORMAT.get(k) for k in kinds]
            fmt = self._formats[kinds] = ",".join(codes) if None not in codes else None  # type: ignore[arg-type]
        if fmt is not None:
            line = fmt % cells
            if (
                "nan" not in line
                and "inf" not in line
                and line.count(",") == len(COLUMNS) - 1
                and '"' not in line
                and "\n" not in line
                and "\r" not in line
            ):
                self._file.write(line + "\r\n")  # the CSV writer's line terminator
                self.rows += 1
                return
        self.row_reference(values)

    def row_reference(self, values: dict[str, float | str | bool]) -> None:
        """Write one row through the CSV writer, cell by cell: floats ``.7g`` (empty when not
        finite), bools 0/1, missing columns empty."""
        if self._file is None:
            return
        out = []
        for c in COLUMNS:
            v = values.get(c, "")
            if isinstance(v, bool):
                v = int(v)
            elif isinstance(v, float):
                v = f"{v:.7g}" if math.isfinite(v) else ""
            out.append(v)
        self._writer.writerow(out)
        self.rows += 1

    def close(self) -> None:
        if self._file is not None:
            self._file.flush()
            self._file.close()
            self._file = None

    def __enter__(self) -> FlightLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def read_log(path: Path | str) -> dict[str, list[Any]]:
    """Read a flight log back: column name → list of values (floats where numeric)."""
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        cols: dict[str, list[Any]] = {c: [] for c in reader.fieldnames or ()}
        for row in reader:
            if None in row.values() or None in row:  # a torn last line, or not this format
                continue
            for c, v in row.items():
                if c == "state":
                    cols[c].append(v)
                else:
                    try:
                        cols[c].append(float(v) if v != "" else math.nan)
                    except (TypeError, ValueError):
                        cols[c].append(math.nan)
    return cols


def flight_row(
    state: str,
    autopilot_time_s: float,
    s: VehicleState,
    compute_us: float,
    deadline_miss: bool,
    t_mission_s: float = math.nan,
    out: FlightOutput | None = None,
    target: object = None,
    wheels: tuple[float, float] = (math.nan, math.nan),
    measured_wheels: tuple[float | None, float | None] | None = None,
) -> dict[str, float | str | bool]:
    """One log row (pure): state, attitude rad, rates rad/s, position m, and with ``out`` the
    references, errors, wrench (N, N·m), rotor and commanded wheel speeds (rad/s)."""
    row: dict[str, float | str | bool] = {
        "t_s": t_mission_s,
        "autopilot_time_s": autopilot_time_s,
        "state": state,
        "roll": s.roll_rad,
        "pitch": s.pitch_rad,
        "yaw": s.yaw_rad,
        "p": s.p_rad_s,
        "q": s.q_rad_s,
        "r": s.r_rad_s,
        "x": s.x_m,
        "y": s.y_m,
        "vx": s.vx_m_s,
        "vy": s.vy_m_s,
        "deadline_miss": deadline_miss,
        "compute_us": compute_us,
    }
    if measured_wheels is not None:
        wl, wr = measured_wheels
        row["wl_meas"] = wl if wl is not None else math.nan
        row["wr_meas"] = wr if wr is not None else math.nan
    if out is not None:
        sp = out.allocation.speeds
        row.update(
            roll_ref=out.roll_ref.y,
            pitch_ref=out.pitch_ref.y,
            yaw_ref=out.yaw_ref.y,
            yaw_rate_ref=out.yaw.rate_ref,
            roll_err=out.roll.error,
            pitch_err=out.pitch.error,
            yaw_err=out.yaw.tracking_error,
            yaw_rate_err=out.yaw.error,
            u1_n=out.wrench.thrust_n,
            tau_roll_nm=out.wrench.roll_nm,
            tau_pitch_nm=out.wrench.pitch_nm,
            tau_yaw_nm=out.wrench.yaw_nm,
            w1=sp.rotors_rad_s[0],
            w2=sp.rotors_rad_s[1],
            w3=sp.rotors_rad_s[2],
            w4=sp.rotors_rad_s[3],
            wl=wheels[0],
            wr=wheels[1],
            eta_roll=out.roll.eta_hat,
            eta_pitch=out.pitch.eta_hat,
            eta_yaw=out.yaw.eta_hat,
            gain_yaw=out.yaw.gain,
            breached=out.roll.breached or out.pitch.breached or out.yaw.breached,
            saturated=out.roll.saturated
            or out.pitch.saturated
            or out.yaw.saturated
            or out.allocation.rotor_saturated
            or out.allocation.wheel_saturated,
        )
        if isinstance(target, PositionReference):
            row.update(x_ref=target.x_m, y_ref=target.y_m)
    return row
