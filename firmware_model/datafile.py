"""Reading a user's data file (a parameter override, a scenario, a fault schedule): one
reader, one set of messages.

``read_data(path, error, what)`` returns what a ``.json`` file (JSON) or any other file
(TOML) holds. Every way it can fail is bad input and raises ``error`` (a ``UserError``
subclass of the caller's) with a message that names the file: it cannot be read, it is not
UTF-8 text, it is not valid TOML or JSON, or it nests too deeply for the parser. What the
data must contain is the caller's to check.
"""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

from firmware_model.errors import UserError

__all__ = ["read_data"]


def read_data(path: str | Path, error: type[UserError], what: str):
    """The data of the TOML or JSON file ``path``; ``error`` names ``path`` and, when it
    cannot be read, ``what`` it is ("the parameter file", "scenario", ...)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise error(f"{path}: cannot read {what} ({exc.strerror or exc})") from None
    except UnicodeDecodeError as exc:
        raise error(f"{path}: not a UTF-8 text file (byte {exc.start}: {exc.reason})") from None
    try:
        return json.loads(text) if path.suffix == ".json" else tomllib.loads(text)
    except (json.JSONDecodeError, tomllib.TOMLDecodeError) as exc:
        raise error(f"{path}: not valid {path.suffix[1:] or 'toml'}: {exc}") from None
    except RecursionError:
        raise error(f"{path}: nested too deeply") from None
