"""What the figures and the report call things: case and gain labels, the paper's names
of its benchmark cases, the display name, unit and scale of a column (no matplotlib).

Labels go into matplotlib text, which parses ``$...$`` as mathtext; text not written by
bikepark (group names, paths) goes through :func:`plain_text` first.
"""

from __future__ import annotations

import math

#: Metrics drawn as maps over (x0, y0): column -> (title, unit, scale to display unit).
MAP_METRICS = {
    "t_park": ("parking time t_park", "s", 1.0),
    "peak_abs_steer": ("peak |steering angle φ|", "deg", 180.0 / math.pi),
    "peak_abs_accel": ("peak |acceleration a|", "m/s²", 1.0),
    "path_length": ("path length", "m", 1.0),
    "cusps": ("cusps (direction reversals)", "-", 1.0),
}

#: Settings shown in other units: column -> (label, unit, scale).
DISPLAY = {
    "plant_steer_limit": ("steering limit", "deg", 180 / math.pi),
    "plant_steer_rate_limit": ("steering rate limit", "deg/s", 180 / math.pi),
    "plant_steer_lag": ("steering lag", "s", 1.0),
    "plant_accel_limit": ("acceleration limit", "m/s²", 1.0),
    "plant_accel_rate_limit": ("jerk limit", "m/s³", 1.0),
    "plant_accel_lag": ("acceleration lag", "s", 1.0),
    "plant_delay": ("dead time", "s", 1.0),
    "plant_wheelbase": ("plant wheelbase", "m", 1.0),
    "sensing_sample_time": ("sample time", "s", 1.0),
    "sensing_noise_x": ("position noise x (std)", "m", 1.0),
    "sensing_noise_y": ("position noise y (std)", "m", 1.0),
    "sensing_noise_theta": ("heading noise (std)", "deg", 180 / math.pi),
    "sensing_noise_v": ("speed noise (std)", "m/s", 1.0),
}

#: The start's heading and speed as panel keys: column -> (label, unit, scale).
START_DISPLAY = {"theta0": ("θ0", "deg", 180 / math.pi), "v0": ("v0", "m/s", 1.0)}


def plain_text(text) -> str:
    """``text`` (a group name, a path: anything not written by bikepark) with every ``$``
    escaped, so matplotlib draws it as it is instead of parsing it as mathtext (an
    unbalanced ``$\\frac{$`` would otherwise stop the report)."""
    return str(text).replace("$", r"\$")


def gains_label(row) -> str:
    """The legend label of a cases row: its controller type's ``label`` filled in with
    the row's parameters (``"k = (0.6, 1.4, 1, 2)"`` for the paper's law), or the type's
    name (``"reeds_shepp"``) for a type without one, or one neither installed nor
    imported by this process (:func:`bikepark.controllers.known`)."""
    from ..controllers import DEFAULT_CONTROLLER, known

    name = getattr(row, "controller", DEFAULT_CONTROLLER)
    ctype = known(name)
    if ctype is None:
        return str(name)
    try:
        return ctype.legend(row)
    except (AttributeError, KeyError, ValueError):  # a row without its parameter columns
        return str(name)


def paper_name(row) -> str | None:
    """Name of the paper's benchmark case matching the cases row ``row`` (Sec. V:
    ``"forward, y0 = +1"``...), or None."""
    from ..sim.case import LOOP_NORMALIZED, paper_cases

    if getattr(row, "loop", LOOP_NORMALIZED) != LOOP_NORMALIZED:
        return None
    for name, c in paper_cases().items():
        values = (c.x0, c.y0, c.theta0, c.v0, *c.controller.as_array(), *c.target)
        got = (row.x0, row.y0, row.theta0, row.v0, row.k1, row.k2, row.k3, row.k4,
               row.wheelbase, row.target_x, row.target_y, row.target_theta)
        if all(math.isclose(a, b, rel_tol=1e-12, abs_tol=1e-12)
               for a, b in zip(values, got, strict=True)):
            return name.replace(" y0=", ", y0 = ")
    return None


def is_paper_run(cases) -> bool:
    """True if the run's cases are exactly the paper's four benchmark cases."""
    from ..sim.case import paper_cases

    names = {paper_name(r) for r in cases.itertuples()}
    return len(cases) == len(paper_cases()) and None not in names and len(names) == len(cases)


def case_label(row, with_gains: bool = True, escape: bool = True) -> str:
    """Legend label of a case: the paper's name if it is a benchmark case, else the
    group and initial condition; then the gains. ``escape``: the group through
    :func:`plain_text` (for matplotlib; ``False`` for plain-text files)."""
    name = paper_name(row)
    if name is None:
        group = plain_text(row.group) if escape else row.group
        name = (f"{group}: ({row.x0:g}, {row.y0:g}) m, θ0 = "
                f"{math.degrees(row.theta0):.0f}°, v0 = {row.v0:g} m/s")
    return f"{name}; {gains_label(row)}" if with_gains else name


def column_display(column: str) -> tuple[str, str, float]:
    """``(label, unit, scale)`` of a setting's column (:data:`DISPLAY`; the column's own
    name, no unit and scale 1 for the others)."""
    if column in DISPLAY:
        return DISPLAY[column]
    return column, "", 1.0


def setting_label(column: str, frames) -> tuple[str, str, float]:
    """``(label, unit, scale)`` of a swept setting; the std of ``x`` reads as the position
    noise where every frame sweeps ``y`` with it (``noise.position`` in the spec)."""
    label, unit, scale = column_display(column)
    if column == "sensing_noise_x" and frames and all(
            "sensing_noise_y" in f and f["sensing_noise_x"].equals(f["sensing_noise_y"])
            for f in frames):
        label = "position noise, x and y (std)"
    return label, unit, scale


def value_text(value, scale: float) -> str:
    """A setting's value in its display unit (``"none"`` for no value: no limit)."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "none"
    if isinstance(value, str):
        return value
    return f"{value * scale:.3g}"


def length_text(value: float) -> str:
    """A length [m] for a legend: in cm below 1 m (``0.01`` -> ``"1 cm"``), else in m."""
    return f"{value * 100:g} cm" if abs(value) < 1.0 else f"{value:g} m"
