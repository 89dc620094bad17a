"""The `quadswarm` command: one dispatcher, each subcommand's flags live in its own module.

Subcommand modules are imported only when chosen, so `quadswarm agent` never pays for the
formation service and `quadswarm gcs` never loads the vehicle model.
"""
from __future__ import annotations

import argparse
import importlib
import sys

# subcommand -> ("module:function", one-line help). Each function takes argv (list[str]) and
# returns an exit code.
COMMANDS = {
    "agent": ("sitl.agent:main", "run one simulated vehicle (an ArduCopter-like MAVLink SITL)"),
    "spawn": ("sitl.spawn:main", "run N agents from one command, with a status table"),
    "gcs": ("gcs.service:main", "the formation service: fly N agents in formation"),
    "demo": ("gcs.demo:main", "the thesis scenario (section 6.4) with both methods: tables and plots"),
    "plot": ("gcs.plot:main", "draw the thesis's figures from a --record CSV"),
    "figures": ("sitl.figures:main", "reproduce the chapter 3 and 4 figures of the flight core"),
    "router": ("sitl.router:main", "a Zenoh router for multi-host swarms"),
}


class Parser(argparse.ArgumentParser):
    """An ArgumentParser whose mistakes are one line on stderr and exit code 2."""

    def error(self, message: str):  # noqa: D401 - argparse hook
        self.exit(2, f"{self.prog}: error: {message}\n")


def usage_error(prog: str, message: str) -> int:
    """Report a user's mistake found after parsing (a bad value, an impossible shape)."""
    print(f"{prog}: error: {message}", file=sys.stderr)
    return 2


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        print("usage: quadswarm COMMAND [flags]   (quadswarm COMMAND --help for its flags)\n")
        for name, (_, text) in COMMANDS.items():
            print(f"  {name:<8} {text}")
        return 0 if argv else 2
    name, rest = argv[0], argv[1:]
    if name not in COMMANDS:
        return usage_error("quadswarm", f"unknown command {name!r} (one of: {', '.join(COMMANDS)})")
    module_name, func_name = COMMANDS[name][0].split(":")
    func = getattr(importlib.import_module(module_name), func_name)
    try:
        return int(func(rest) or 0)
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
