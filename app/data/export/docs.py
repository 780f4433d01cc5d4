"""The generated part of ``docs/data.md``: every file and column, from the column descriptions.

``python -m app.data.export.docs`` rewrites the part between the two markers; a test fails when
the page is out of date.
"""

from __future__ import annotations

import sys
from pathlib import Path

from app.data.export.columns import DEFAULT_WIDE, TABLES
from app.data.export.writers import column_markdown

BEGIN = "<!-- generated from app/data/export/columns.py: begin -->"
END = "<!-- generated from app/data/export/columns.py: end -->"
PAGE = Path(__file__).resolve().parents[3] / "docs" / "data.md"


def generated() -> str:
    lines = [BEGIN, ""]
    for table in (*TABLES, DEFAULT_WIDE):
        lines += column_markdown(table)
    lines.append(
        "`participants_wide.csv` is shown for the default protocol; its columns follow the "
        "study's conditions (`{condition}_...`), fluency items (`{condition}_{item}`) and, "
        "when NASA-TLX is on, `{condition}_tlx_{item}`. The `codebook.md` and "
        "`datapackage.json` of an export describe its own columns."
    )
    lines += ["", END]
    return "\n".join(lines)


def updated(text: str) -> str:
    start, end = text.index(BEGIN), text.index(END) + len(END)
    return text[:start] + generated() + text[end:]


def main() -> int:
    text = PAGE.read_text(encoding="utf-8")
    new = updated(text)
    if new != text:
        PAGE.write_text(new, encoding="utf-8")
        print(f"updated {PAGE}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
