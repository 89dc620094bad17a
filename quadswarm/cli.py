"""Flag helpers every subcommand shares (the dispatcher is `quadswarm.__main__`).

A user's mistake is one line on stderr and exit code 2 (`Parser`, `usage_error`), never a
traceback. `parse_args_with_config` lets a whole run be given as a TOML file (`--config`),
with command-line flags overriding it; `--help` shows every flag's default.
"""
from __future__ import annotations

import argparse
import math
import sys

def _has_default(action) -> bool:
    d = action.default
    # identity, not equality: a default of 0 is a default to show, False (an off switch) is not
    return bool(action.option_strings) and d is not None and d is not argparse.SUPPRESS and d is not False \
        and d != []


class _DefaultsFormatter(argparse.HelpFormatter):
    """Every optional flag's help ends with its default (unless the text already names one)."""

    def _get_help_string(self, action):
        text = action.help or ""
        if "default" in text or not _has_default(action):
            return text
        return f"{text} (default: %(default)s)"


class Parser(argparse.ArgumentParser):
    """An ArgumentParser whose mistakes are one line on stderr and exit code 2."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("formatter_class", _DefaultsFormatter)
        super().__init__(*args, **kwargs)

    def format_help(self):
        for action in self._actions:
            if action.help is None and _has_default(action):
                action.help = "(default: %(default)s)"
        return super().format_help()

    def error(self, message: str):  # noqa: D401 - argparse hook
        self.exit(2, f"{self.prog}: error: {message}\n")


def usage_error(prog: str, message: str) -> int:
    """Report a user's mistake found after parsing (a bad value, an impossible shape)."""
    print(f"{prog}: error: {message}", file=sys.stderr)
    return 2


# ---- values shared by several commands ---------------------------------------------------------
def parse_triple(text: str, what: str) -> tuple[float, float, float]:
    """'N,E,D' -> three finite floats; raises ValueError naming `what`."""
    parts = text.split(",")
    if len(parts) != 3:
        raise ValueError(f"{what} needs three comma-separated numbers, got {text!r}")
    try:
        vals = tuple(float(p) for p in parts)
    except ValueError:
        raise ValueError(f"{what}: not a number in {text!r}") from None
    if not all(math.isfinite(v) for v in vals):
        raise ValueError(f"{what}: values must be finite")
    return vals


def parse_speedup(text: str) -> float:
    """'max' -> inf; else a positive finite float (sim seconds per wall second)."""
    if str(text).strip().lower() == "max":
        return math.inf
    try:
        s = float(text)
    except ValueError:
        raise ValueError(f"--speedup must be a positive number or 'max', got {text!r}") from None
    if not math.isfinite(s) or s <= 0 or s > 1e6:
        raise ValueError(f"--speedup must be a positive number or 'max', got {text!r}")
    return s


# ---- --config FILE.toml --------------------------------------------------------------------------
def _flag_of(action) -> str | None:
    longs = [o for o in action.option_strings if o.startswith("--")]
    return longs[0] if longs else None


def _config_tokens(parser: argparse.ArgumentParser, path: str, skip: set) -> list[str]:
    """A TOML run file as command-line tokens. Keys are flag names (`max-speed` or `max_speed`),
    at the top level or inside any table (tables only group them, as --help does)."""
    import tomllib
    try:
        with open(path, "rb") as f:
            data = tomllib.load(f)
    except OSError as e:
        raise ValueError(f"--config {path}: {e.strerror or e}") from None
    except tomllib.TOMLDecodeError as e:
        raise ValueError(f"--config {path}: not valid TOML: {e}") from None
    by_name = {}
    for action in parser._actions:
        flag = _flag_of(action)
        if flag and flag not in ("--help", "--config"):
            by_name[flag[2:].replace("-", "_")] = action

    def flat(table, where):
        for key, value in table.items():
            if isinstance(value, dict):
                yield from flat(value, f"{where}{key}.")
            else:
                yield f"{where}{key}", key, value

    tokens: list[str] = []
    for full, key, value in flat(data, ""):
        action = by_name.get(key.replace("-", "_"))
        if action is None:
            raise ValueError(f"--config {path}: unknown setting {full!r} (settings are the command's flag names)")
        flag = _flag_of(action)
        if action in skip:
            continue                      # given on the command line: that wins
        if isinstance(action, (argparse._StoreTrueAction, argparse._StoreFalseAction)):
            if not isinstance(value, bool):
                raise ValueError(f"--config {path}: {full} must be true or false")
            if value == isinstance(action, argparse._StoreTrueAction):
                tokens.append(flag)
            continue
        values = value if isinstance(value, list) else [value]
        if isinstance(value, list) and not isinstance(action, argparse._AppendAction):
            raise ValueError(f"--config {path}: {full} takes one value, not a list")
        for v in values:
            if isinstance(v, (dict, list)):
                raise ValueError(f"--config {path}: {full}: a value must be a number, string or boolean")
            text = ("true" if v else "false") if isinstance(v, bool) else str(v)
            tokens.append(f"{flag}={text}")
    return tokens


def parse_args_with_config(parser: argparse.ArgumentParser, argv: list[str] | None):
    """parse_args, where `--config FILE` (TOML) supplies any flag and the command line overrides it.

    Raises SystemExit as parse_args does (2 with one line for a bad flag, a bad file or a bad value
    in the file)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--config")
    known, rest = pre.parse_known_args(argv)
    if known.config is None:
        return parser.parse_args(rest)
    given = set()
    for action in parser._actions:
        for opt in action.option_strings:
            if any(a == opt or a.startswith(opt + "=") for a in rest):
                given.add(action)
    try:
        tokens = _config_tokens(parser, known.config, given)
    except ValueError as e:
        parser.error(str(e))
    return parser.parse_args(tokens + rest)


def add_config_flag(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", metavar="RUN.toml",
                        help="read any of these flags from a TOML file (keys are flag names, tables group "
                             "them); flags given here override the file")
