"""A setting spelled as text (a flag, a config file) read into its enum, or a one-line reason."""
from __future__ import annotations

import enum


def choice(kind: type[enum.StrEnum], value, flag: str):
    """`value` (a member of `kind` or its value) as the member; ValueError naming `flag` and the choices."""
    try:
        return kind(value)
    except ValueError:
        raise ValueError(f"{flag} must be one of {', '.join(kind)}, got {value!r}") from None


def values(kind: type[enum.StrEnum]) -> list[str]:
    """The spellings of `kind`'s members, as plain strings (argparse's choices: its messages quote them)."""
    return [m.value for m in kind]
