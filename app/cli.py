"""The `sartrust` command.

Each subcommand lives in the package it belongs to and is imported only when it runs, so that
`sartrust fit` starts without loading the web server (and the reverse). A subcommand module
exposes `build_parser(command: str) -> argparse.ArgumentParser` (`command` is the subcommand's
name, so one module can serve several, e.g. `fit` and `infer`) and `run(args) -> int`; `args.command`
holds the name again when `run` is called.
"""

from __future__ import annotations

import importlib
import sys

# name -> (module, one-line description)
COMMANDS: dict[str, tuple[str, str]] = {
    "play": ("app.game.play_cli", "play one trial headless with the scripted human"),
    "fit": ("app.trust.cli", "fit the relational event model (theta) to an event log"),
    "infer": ("app.trust.cli", "run the online Bayesian trust filter over an event log"),
    "validate": ("app.validity.cli", "measure the trust filter against known synthetic trust"),
    "serve": ("app.live.cli", "run the study server"),
    "check": ("app.web.check", "check a server's configuration and print what to fix"),
    "db": ("app.live.cli", "database: upgrade, current, backup, restore"),
    "proxy-config": (
        "app.live.hosting.proxy",
        "print the HAProxy configuration for several workers",
    ),
    "bots": ("app.bots.cli", "drive scripted participants through a running server"),
    "admin": ("app.console.cli", "experimenter accounts of the console (add, list, remove)"),
    "export": ("app.analysis.cli", "export a study's data: tidy CSV, Data Package, codebook"),
    "analyze": ("app.analysis.cli", "the paper's analysis of a study: HTML report, JSON, CSV"),
    "protocol": (
        "app.analysis.protocol_cli",
        "protocol files: new NAME (a starter), check FILE, plan FILE, list",
    ),
    "simulate": ("app.simulation.cli", "a whole study headless with synthetic participants"),
    "power": ("app.simulation.power", "power of the study's tests by sample size (simulated)"),
}


def _usage() -> str:
    lines = ["usage: sartrust COMMAND [options]", "", "commands:"]
    lines += [f"  {name:<8} {desc}" for name, (_, desc) in COMMANDS.items()]
    lines += ["", "sartrust COMMAND --help shows a command's options."]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if not argv or argv[0] in ("-h", "--help"):
        print(_usage())
        return 0
    if argv[0] == "--version":
        from app import __version__

        print(__version__)
        return 0
    name, rest = argv[0], argv[1:]
    if name not in COMMANDS:
        print(f"sartrust: unknown command {name!r}\n\n{_usage()}", file=sys.stderr)
        return 2
    module = importlib.import_module(COMMANDS[name][0])
    parser = module.build_parser(name)
    args = parser.parse_args(rest)
    args.command = name
    return int(module.run(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
