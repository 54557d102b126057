"""The stages layer: one module per stage of the pipeline (docs/design.md §1).

A stage owns its files: the paths it reads and writes, its artifacts' one
loader and one writer, progress reporting and every message that names a
command-line flag. The command line (:mod:`tbmpc_cli.cli`) and ``tbmpc run``
(:mod:`.pipeline`) both call these functions; the domain packages below take
arrays and settings dataclasses only.
"""
