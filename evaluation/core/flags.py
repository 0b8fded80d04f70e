"""How the command line's values are read and checked, shared by the CLI's commands and the
studies': comma lists (:func:`comma_items`) and one setting given as a flag
(:func:`check_flag`). Light: the standard library and the errors, so a study's ``--help`` loads
nothing more."""

from __future__ import annotations

import dataclasses

from .errors import ConfigError


def comma_items(text: str, flag: str, what: str = "names") -> list[str]:
    """The items of the comma list ``text`` given as ``flag``: ``what`` (names) separated by
    single commas (spaces around one are dropped), each once. The one parser of the command
    line's lists: an empty list (``--fields=``), an empty item (``aefe,``, ``kinematic,,mujoco``)
    or an item given twice is a one-line ConfigError naming ``flag`` and the item."""
    items = [v.strip() for v in text.split(",")]
    if not text.strip():
        raise ConfigError(f"{flag} is empty (give {what} separated by single commas)")
    if "" in items:
        raise ConfigError(f"{flag}: empty item in {text!r} (give {what} separated by single commas)")
    seen = set()
    for item in items:
        if item in seen:
            raise ConfigError(f"{flag}: {item} is given twice")
        seen.add(item)
    return items


def check_flag(parameter, flag: str, value) -> None:
    """``value`` given as ``flag`` checked against the setting ``parameter``: the one-line
    error names the flag the user typed (``--sensor-noise``), not the setting."""
    from planners.registry import ComponentError  # the planners load only when a value is checked

    try:
        dataclasses.replace(parameter, name=flag).check(value)
    except ComponentError as err:
        raise ConfigError(str(err)) from None
