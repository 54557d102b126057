"""The build report: the numbers a reader of the paper looks for, beside the paper's, with the figures.

A domain package (docs/design.md §1): :mod:`.document` is the document model (headings,
paragraphs, tables, images) and its Markdown and HTML renderers; :mod:`.compose` turns a
:class:`.compose.Build` of already loaded artifacts into the report's blocks, in the paper's
order. Reading the build directory, the staleness of its artifacts and writing the pages are
the report stage's (:mod:`tbmpc_cli.stages.report`).
"""

from __future__ import annotations

from tbmpc_cli.core.errors import TbmpcError


class ReportError(TbmpcError):
    """The report cannot be made (a required artifact is missing or corrupt, the output is unwritable)."""
