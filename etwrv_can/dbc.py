"""Locate and load the project's CAN database, etwrv.dbc.

The file lives in ``dbc/`` at the top of the repository; an installed wheel carries it as the
data package ``etwrv_can.data`` (not ``etwrv_can.dbc``: that name is this module, and in a wheel
a package directory of the same name would shadow it). :func:`dbc_path` finds it through
:mod:`importlib.resources` first and falls back to the checkout, so it works both installed and
from a source tree.
"""

from __future__ import annotations

import functools
import importlib.resources
import pathlib

import cantools
from cantools.database.can import Database

DBC_FILE_NAME = "etwrv.dbc"
DBC_PACKAGE = "etwrv_can.data"


def dbc_path() -> pathlib.Path:
    """Return the path of etwrv.dbc (installed package data, else the source checkout).

    Raises FileNotFoundError with both places tried when neither exists.
    """
    tried: list[str] = []
    try:
        resource = importlib.resources.files(DBC_PACKAGE) / DBC_FILE_NAME
        candidate = pathlib.Path(str(resource))
        if candidate.is_file():
            return candidate
        tried.append(str(candidate))
    except (ModuleNotFoundError, TypeError):
        tried.append(f"package {DBC_PACKAGE}")
    checkout = pathlib.Path(__file__).resolve().parent.parent / "dbc" / DBC_FILE_NAME
    if checkout.is_file():
        return checkout
    tried.append(str(checkout))
    raise FileNotFoundError(f"{DBC_FILE_NAME} not found; tried: {', '.join(tried)}")


def load_database(path: pathlib.Path | None = None) -> Database:
    """Parse the DBC with cantools (strict: overlapping signals are an error).

    Called once at start-up; the hot path uses the compiled codec, never this object.
    """
    db = cantools.database.load_file(
        str(path if path is not None else dbc_path()), database_format="dbc", strict=True
    )
    if not isinstance(db, Database):  # pragma: no cover - a .dbc always gives a CAN database
        raise TypeError(f"{path}: not a CAN database")
    return db


@functools.cache
def shared_database() -> Database:
    """The DBC parsed once per process (:func:`load_database`), shared by the codec and
    etwrv_can.ids; read it, never change it."""
    return load_database()
