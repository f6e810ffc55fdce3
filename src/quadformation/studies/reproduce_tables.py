"""The reproduction's markdown tables: one formatter, and a spec per table.

:func:`markdown` draws every table of :mod:`quadformation.studies.reproduce`: a provenance
comment, a header row, one line per result row and the footnote lines. A table is
a :class:`Table` spec: its title, its columns (each a :class:`Column`: header text
and a function from a row dict to its cell) and its footnote, so each public
``format_*`` function is one call on its spec; the cell helpers (numbers, times,
control periods, the diverged / crash status) live here too.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from ..control.gains import PRESETS
from ..task import metrics

Row = dict[str, Any]
_WINDOW = metrics.FINAL_WINDOW  # s, the final window of the rows' metrics


@dataclass(frozen=True)
class Column:
    """One column of a table: its header text and the cell it draws from a row."""

    header: str
    cell: Callable[[Row], str]


Footnote = Sequence[str] | Callable[[Sequence[Row]], Sequence[str]]


@dataclass(frozen=True)
class Table:
    """One table: the title of its provenance comment, its columns, and its footnote
    lines (or a function of the rows that gives them)."""

    title: str
    columns: tuple[Column, ...]
    footnote: Footnote = ()


def draw(table: Table, rows: Sequence[Row], meta: dict[str, Any] | None = None) -> str:
    """``table`` over ``rows`` as markdown (see :func:`markdown`)."""
    footnote = table.footnote(rows) if callable(table.footnote) else table.footnote
    return markdown(table.title, table.columns, rows, meta, footnote)


def markdown(
    title: str,
    columns: Sequence[Column],
    rows: Sequence[Row],
    meta: dict[str, Any] | None = None,
    footnote: Sequence[str] = (),
) -> str:
    """A table as markdown: the provenance comment of ``meta`` (none if None) named
    ``title``, the header and one line per row, then the ``footnote`` lines."""
    lines = _md_head([c.header for c in columns])
    lines += [_md_row([c.cell(r) for c in columns]) for r in rows]
    note = "\n\n" + "\n".join(footnote) + "\n" if footnote else "\n"
    return _header(meta, title) + "\n".join(lines) + note


# ------------------------------------------------------------------- cells
def ms(tc: float) -> str:
    """A control period in s as milliseconds, e.g. ``10``."""
    return f"{tc * 1000:g}"


def status(r: Row) -> str:
    """The "diverged / crash reason" cell of a row of metrics."""
    if r.get("crashed"):
        return f"yes: {r['crashed']} at {r['duration']:.2f} s"
    if r.get("diverged"):
        return f"yes: steady error > {metrics.DIVERGENCE_ERROR:g} m"
    return "no"


def _time(v: float | None) -> str:
    return "never" if v is None else f"{v:.2f}"


def _num(v: Any, digits: int = 3) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "—"
    return f"{v:.{digits}g}"


def _md_row(cells: Sequence[str]) -> str:
    """A markdown table row; a literal "|" inside a cell is escaped."""
    return "| " + " | ".join(str(c).replace("|", "\\|") for c in cells) + " |"


def _md_head(cols: Sequence[str]) -> list[str]:
    return [_md_row(cols), "|" + "|".join("---" for _ in cols) + "|"]


def _header(meta: dict[str, Any] | None, title: str) -> str:
    if meta is None:
        return ""
    return (
        f"<!-- {title}: quadformation {meta['package_version']}, numpy {meta['numpy_version']},"
        f" {meta['date']}, duration {meta['duration']:g} s, command: {meta['command']} -->\n\n"
    )


# ----------------------------------------------------------------- columns
def _text(header: str, key: str) -> Column:
    return Column(header, lambda r: r[key])


def _number(header: str, key: str, digits: int = 3) -> Column:
    """``—`` for None or non-finite, else ``digits`` significant digits."""
    return Column(header, lambda r: _num(r[key], digits))


def _formatted(header: str, key: str, spec: str) -> Column:
    return Column(header, lambda r: format(r[key], spec))


def _holds(header: str, key: str) -> Column:
    return Column(header, lambda r: "yes" if r[key] else "no")


def _unless_ideal(column: Column) -> Column:
    """``n/a`` on the ideal plant (no attitude loop), else ``column``'s cell."""
    return Column(column.header, lambda r: "n/a" if r["plant"] == "ideal" else column.cell(r))


_GAINS = _text("gains", "gains")
_TC = Column("Tc ms", lambda r: ms(r["control_period"]))
_T5 = Column("T*5cm s", lambda r: _time(r["convergence_time_5cm"]))
_T1 = Column("T*1cm s", lambda r: _time(r["convergence_time_1cm"]))
_EF_FINAL = _number("RMS E_f final m", "formation_error_rms_final")
_EC_FINAL = _number("RMS E_c final m", "centroid_error_rms_final")
_OBS_ATTITUDE = _number("RMS obs err d'", "observer_error_rms_attitude")
_TILT = _number("peak tilt deg", "peak_tilt_deg", 3)
_TORQUE = _number("peak |τ|", "peak_torque")
_RHO1, _RHO2 = _formatted("ρ1", "rho1", "g"), _formatted("ρ2", "rho2", "g")
_STATUS = Column("diverged / crash reason", status)
# (the columns above serve more than one table)


def _window(r: Row) -> str:
    return r["window"] + ("" if r["steady_state"] else " (diverged run: no steady state)")


def _accuracy_note(r: Row) -> str:
    if r["diverged"]:
        return "diverged"
    return "observer not run (ideal plant)" if not r["observer_run"] else ""


def _first(rows: Sequence[Row], key: str, default: Any) -> Any:
    return rows[0][key] if rows else default


def _gain_sweep_note(rows: Sequence[Row]) -> list[str]:
    base = _first(rows, "base", "fast_attitude")
    return [
        f"Coupled plant, a_d = 2√a_p, every other gain from the {base!r} preset "
        "(position loop and position observer as printed; attitude observer ρ1, ρ2 as shown)."
    ]


def _observer_sweep_note(rows: Sequence[Row]) -> list[str]:
    base, seed = _first(rows, "base", "fast_attitude"), _first(rows, "seed", 0)
    return [
        f"Coupled plant, every gain except ρ1, ρ2 from the {base!r} preset, seed {seed};"
        f" each scenario at its own duration. RMS over the final {_WINDOW:g} s; RMS obs err d':"
        " ‖d̂' − d'‖ (rad/s², all agents and axes) over that window."
    ]


# ------------------------------------------------------------------ tables
GRID = Table(
    "Reproduction grid",
    (
        _GAINS,
        _text("plant", "plant"),
        _text("derivative", "derivative"),
        _TC,
        _T5,
        _T1,
        _EF_FINAL,
        _EC_FINAL,
        _number("RMS obs err δ", "observer_error_rms_position"),
        _unless_ideal(_OBS_ATTITUDE),
        _number("peak T N", "peak_thrust"),
        _TILT,
        _unless_ideal(_TORQUE),
        _number("min sep m", "min_separation"),
        _STATUS,
    ),
    (
        "T*: first time after which max(E_f, E_c) stays below 5 cm / 1 cm to the end",
        '("never": not below at the end, or the run crashed). RMS over the final',
        f"{_WINDOW:g} s; E_f formation error, E_c centroid error (m). Observer errors: RMS over",
        "the final window of ‖δ̂ − δ‖ (m/s², all agents and axes) and ‖d̂' − d'‖ (rad/s²)",
        "over the samples with an estimate.",
        "peak |τ| is the largest rotor-force difference τ of (32) (N). Ideal plant: no",
        'attitude loop, so no attitude observer and no torque ("n/a"). Diverged: crashed,',
        f"non-finite, or steady error above {metrics.DIVERGENCE_ERROR:g} m; for a crashed run",
        f'the "final window" is the last {_WINDOW:g} s before the crash (or the whole run).',
    ),
)
#: The grid table's column headers (``metrics.md``).
TABLE_COLUMNS = tuple(c.header for c in GRID.columns)
GAIN_SWEEP = Table(
    "Attitude-gain sweep",
    (
        _formatted("a_p", "a_p", "g"),
        _formatted("a_d", "a_d", ".3g"),
        _RHO1,
        _RHO2,
        _TC,
        _T5,
        _T1,
        _EF_FINAL,
        _EC_FINAL,
        _TILT,
        _TORQUE,
        _STATUS,
    ),
    _gain_sweep_note,
)
OBSERVER_SWEEP = Table(
    "Attitude-observer sweep",
    (
        _text("scenario", "scenario"),
        _RHO1,
        _RHO2,
        _TC,
        _T5,
        _T1,
        _EF_FINAL,
        _EC_FINAL,
        _OBS_ATTITUDE,
        _formatted("duration s", "duration", "g"),
        _STATUS,
    ),
    _observer_sweep_note,
)
TORQUE_READING = Table(
    "Table 1 attitude disturbance read as a torque",
    (
        _GAINS,
        _TC,
        _number("max |d'| rad/s²", "max_abs_dprime"),
        _number("max |ḋ'| rad/s³", "max_rate_dprime"),
        Column("ρ2", lambda r: f"{PRESETS[r['gains']].rho2:g}"),
        _holds("(31) holds", "condition_31_holds"),
        _T5,
        _EF_FINAL,
        _TILT,
        _STATUS,
    ),
    (
        'Scenario `paper` with `disturbance.attitude_unit = "torque"`: d of Table 1 in N·m,'
        " divided by the true inertia. Coupled plant, derivative source of the preset."
        " max |ḋ'|: largest finite difference of the true lumped d' over the run.",
    ),
)
OBSERVER_CONDITIONS = Table(
    "Observer gain conditions (21)/(31)",
    (
        _GAINS,
        _text("rates from", "rates_from"),
        Column("window", _window),
        _number("M2 = max|δ̇| m/s³", "position_rate_bound"),
        Column("(21) λ1, λ2", lambda r: f"{r['lambda1']:g}, {r['lambda2']:g}"),
        _holds("(21) holds", "condition_21_holds"),
        _number("L2 = max|ḋ'| rad/s³", "attitude_rate_bound"),
        Column("(31) ρ1, ρ2", lambda r: f"{r['rho1']:g}, {r['rho2']:g}"),
        _holds("(31) holds", "condition_31_holds"),
    ),
    (
        "Rates: largest |finite difference| over agents and axes of the logged true lumped"
        " disturbances (sampled at Tc). Conditions as in `control.gains.observer_condition`:"
        " k2 > bound and k1 > √(2/(k2 − bound))·(k2 + bound).",
    ),
)
OBSERVER_ACCURACY = Table(
    "Observer accuracy",
    (
        _text("configuration", "configuration"),
        _text("channel", "channel"),
        _number("per-step resolution", "step_resolution"),
        _number("RMS true signal", "signal_rms"),
        _number("RMS error", "error_rms"),
        _number("max |mean error|", "max_bias"),
        Column("note", _accuracy_note),
    ),
    (
        f"Per-component values (m/s² for δ, rad/s² for d') over the final {_WINDOW:g} s."
        " Per-step resolution: λ2·Tc for the position observer (20), ρ2·h (physics step h)"
        " for the attitude observer (30).",
    ),
)


def format_table(rows: Sequence[Row], meta: dict[str, Any] | None = None) -> str:
    """The grid as a markdown table (None as "—", convergence never reached as "never")."""
    return draw(GRID, rows, meta)


def format_gain_sweep(rows: Sequence[Row], meta: dict[str, Any] | None = None) -> str:
    """The attitude-gain sweep as a markdown table."""
    return draw(GAIN_SWEEP, rows, meta)


def format_observer_sweep(rows: Sequence[Row], meta: dict[str, Any] | None = None) -> str:
    """The attitude-observer sweep as a markdown table."""
    return draw(OBSERVER_SWEEP, rows, meta)


def format_torque_reading(rows: Sequence[Row], meta: dict[str, Any] | None = None) -> str:
    """The torque reading of Table 1's attitude disturbance as a markdown table."""
    return draw(TORQUE_READING, rows, meta)


def format_observer_conditions(rows: Sequence[Row], meta: dict[str, Any] | None = None) -> str:
    """The observer gain conditions as a markdown table."""
    return draw(OBSERVER_CONDITIONS, rows, meta)


def format_observer_accuracy(rows: Sequence[Row], meta: dict[str, Any] | None = None) -> str:
    """The observer accuracy rows as a markdown table."""
    return draw(OBSERVER_ACCURACY, rows, meta)


__all__ = [
    "GAIN_SWEEP",
    "GRID",
    "OBSERVER_ACCURACY",
    "OBSERVER_CONDITIONS",
    "OBSERVER_SWEEP",
    "TABLE_COLUMNS",
    "TORQUE_READING",
    "Column",
    "Table",
    "draw",
    "format_gain_sweep",
    "format_observer_accuracy",
    "format_observer_conditions",
    "format_observer_sweep",
    "format_table",
    "format_torque_reading",
    "markdown",
    "ms",
    "status",
]
