"""The command-line wording of the remedies that domain errors name by key.

The domain never names a flag: an error whose remedy is an option carries
``remedy="recover"`` (:class:`tbmpc_cli.core.errors.TbmpcError`), and the
command line shows it with :func:`describe`.
"""

from __future__ import annotations

from tbmpc_cli.core.errors import TbmpcError

REMEDIES: dict[str, str] = {
    "recover": "rerun with --recover to use what was read",
    "inflate": "inflate W (tbmpc hull --inflate m, or identification.inflate in the config)",
    "controller": "pass --controller controller.json (made by tbmpc export), or fly --scenario identification",
}


def describe(err: TbmpcError) -> str:
    """The error's message, with the wording of its remedy when it names one."""
    remedy = REMEDIES.get(getattr(err, "remedy", None) or "")
    return f"{err}; {remedy}" if remedy else str(err)
