"""``python -m tbmpc_cli``: the same command line as ``tbmpc`` (and named so in its help)."""

from tbmpc_cli.cli import main

if __name__ == "__main__":
    main(prog_name="tbmpc")
