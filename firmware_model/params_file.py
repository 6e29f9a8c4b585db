"""A parameter override file: your own vehicle without editing ``params.py``.

A TOML (or JSON) file with any of the sections of ``firmware_model.params.Params``; what it
leaves out keeps the default (docs/tutorial.md)::

    [vehicle]
    M = 320.0        # mass [kg]
    I = 110.0        # yaw inertia [kg m^2]
    B = 0.8          # track spacing [m]
    tau_max = 60.0   # motor torque limit per side [N m]

    [sensors]
    gnss_rate_hz = 100.0

``load_params(path)`` returns the ``Params`` (frozen, hashed into the gain file like the
defaults). Every problem (unreadable file, bad syntax, an unknown section or field, a value of
the wrong type or out of its physical range) raises ``ParamsFileError`` naming the file and the
field. A parameter set other than the defaults needs its own gain file (the committed one
records the hash of the defaults and is stale for any other set); ``tmv-ftc demo --params``
keeps it in its output directory.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

from firmware_model.datafile import read_data
from firmware_model.errors import UserError
from firmware_model.params import DEFAULT, Params

__all__ = ["ParamsFileError", "load_params", "params_from_dict"]


class ParamsFileError(UserError, ValueError):
    """A parameter override file that cannot be used (the message names the file)."""


#: Fields that must be strictly positive (a zero or negative value has no physical meaning).
_POSITIVE = {
    "vehicle": ("B", "b", "L", "r", "M", "I", "gamma_t", "tau_max", "g", "eps_friction",
                "k_slip", "slip_max"),
    "sensors": ("gnss_rate_hz", "encoder_ppr"),
    "timing": ("controller_period", "plant_step"),
}
#: Fields that may be zero but not negative.
_NON_NEGATIVE = {
    "sensors": ("gnss_sigma_xy", "gnss_sigma_theta", "gnss_resolution_xy",
                "gnss_resolution_theta"),
}


def _check_value(where: str, section: str, name: str, value, default):
    if isinstance(default, str):
        if not isinstance(value, str):
            raise ParamsFileError(f"{where}: {section}.{name}: expected a string, got {value!r}")
        return value
    if isinstance(default, bool) or isinstance(value, bool) or \
            not isinstance(value, (int, float)):
        raise ParamsFileError(f"{where}: {section}.{name}: expected a number, got {value!r}")
    if not math.isfinite(value):
        raise ParamsFileError(f"{where}: {section}.{name}: must be finite, got {value!r}")
    if isinstance(default, int):
        if value != int(value):
            raise ParamsFileError(f"{where}: {section}.{name}: expected an integer, got "
                                  f"{value!r}")
        value = int(value)
    else:
        value = float(value)
    if name in _POSITIVE.get(section, ()) and value <= 0:
        raise ParamsFileError(f"{where}: {section}.{name}: must be > 0, got {value!r}")
    if name in _NON_NEGATIVE.get(section, ()) and value < 0:
        raise ParamsFileError(f"{where}: {section}.{name}: must be >= 0, got {value!r}")
    return value


def params_from_dict(data: dict, where: str = "<params>", base: Params = DEFAULT) -> Params:
    """``base`` with the fields of ``data`` replaced (sections vehicle, sensors, timing and
    the scalar paper_noise_level)."""
    if not isinstance(data, dict):
        raise ParamsFileError(f"{where}: expected a table, got {type(data).__name__}")
    sections = {"vehicle", "sensors", "timing"}
    known = sorted([*sections, "paper_noise_level"])
    changes = {}
    for key, value in data.items():
        if key == "paper_noise_level":
            changes[key] = _check_value(where, "params", key, value, 0.0)
            if changes[key] < 0:
                raise ParamsFileError(f"{where}: paper_noise_level: must be >= 0, got {value!r}")
            continue
        if key not in sections:
            raise ParamsFileError(f"{where}: unknown section {key!r}; expected some of {known!r}")
        if not isinstance(value, dict):
            raise ParamsFileError(f"{where}: {key}: expected a table, got {value!r}")
        current = getattr(base, key)
        fields = {f.name: getattr(current, f.name) for f in dataclasses.fields(current)}
        unknown = sorted(set(value) - set(fields))
        if unknown:
            raise ParamsFileError(f"{where}: {key}: unknown field(s) {unknown!r}; expected some "
                                  f"of {sorted(fields)!r}")
        sub = {name: _check_value(where, key, name, v, fields[name]) for name, v in value.items()}
        if key == "vehicle" and "drive" in sub and sub["drive"] not in ("physical", "paper"):
            raise ParamsFileError(f"{where}: vehicle.drive: expected 'physical' or 'paper', got "
                                  f"{sub['drive']!r}")
        changes[key] = dataclasses.replace(current, **sub)
    params = dataclasses.replace(base, **changes)
    try:
        params.timing.substeps  # noqa: B018 - validates the period / step ratio
    except ValueError as exc:
        raise ParamsFileError(f"{where}: timing: {exc}") from None
    return params


def load_params(path: str | Path, base: Params = DEFAULT) -> Params:
    """The parameter set of an override file (.toml, or .json)."""
    data = read_data(path, ParamsFileError, "the parameter file")
    return params_from_dict(data, where=str(Path(path)), base=base)

