"""docs/design.md §9: the example of using the library without files runs as written."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_the_design_docs_notebook_example_runs():
    text = (ROOT / "docs" / "design.md").read_text(encoding="utf-8")
    section = text[text.index("## 9. The library without files"):]
    (code,) = re.findall(r"```python\n(.*?)```", section, re.S)
    assert "identify(" in code and "design_sets(" in code and "TubeMPC(" in code and "open(" not in code
    namespace: dict = {}
    exec(compile(code, "docs/design.md §9", "exec"), namespace)  # its last line asserts the waypoint was reached
    assert abs(namespace["ctl"].nominal_state[0] - 1.2) < 1e-3
    assert namespace["ctl"].fallbacks == 0
