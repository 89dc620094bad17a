"""The `quadswarm` command: one dispatcher over the subcommands.

Each subcommand's flags live in its own module, imported only when chosen, so `quadswarm agent`
never pays for the formation service and `quadswarm gcs` never loads the vehicle model.
"""
from __future__ import annotations

import importlib
import sys

from quadswarm.cli import usage_error

# subcommand -> ("module:function", one-line help). Each function takes argv (list[str]) and
# returns an exit code.
COMMANDS = {
    "agent": ("quadswarm.sitl.agent:main", "run one simulated vehicle (an ArduCopter-like MAVLink SITL)"),
    "spawn": ("quadswarm.sitl.spawn:main", "run N agents from one command, with a status table"),
    "gcs": ("quadswarm.gcs.service:main", "the formation service: fly N agents in formation"),
    "demo": ("quadswarm.gcs.demo:main", "the thesis scenario (section 6.4) with both methods: tables and plots"),
    "view": ("quadswarm.gcs.view.replay:main", "replay a --record CSV in the browser (the live view's page)"),
    "plot": ("quadswarm.gcs.plot:main", "draw the thesis's figures from a --record CSV"),
    "figures": ("quadswarm.sitl.figures:main", "reproduce the chapter 3 and 4 figures of the flight core"),
    "router": ("quadswarm.sitl.router:main", "a Zenoh router for multi-host swarms"),
    "clock": ("quadswarm.sitl.clock_server:main", "serve a swarm clock that agents join with --clock zenoh"),
}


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
