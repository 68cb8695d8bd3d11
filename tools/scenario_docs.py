"""Regenerate the "Every field" table of docs/scenario.md from twin.model.scenario.

Run: ``python -m uav_twin.tools.scenario_docs`` (tests check that the table lists every field).
"""

from __future__ import annotations

from pathlib import Path

from uav_twin.twin.model.scenario import field_docs

DOC = Path(__file__).resolve().parent.parent / "docs" / "scenario.md"
HEADER = "## Every field\n"


def table() -> str:
    rows = ["| field | default | unit | meaning |", "|---|---|---|---|"]
    for name, default, unit, doc in field_docs():
        if isinstance(default, tuple):
            default = f"[{len(default)} values]" if default else "[]"
        rows.append(f"| `{name}` | {default} | {unit} | {doc} |")
    return "\n".join(rows) + "\n"


def main() -> None:
    text = DOC.read_text()
    head = text[: text.index(HEADER) + len(HEADER)]
    DOC.write_text(head + "\n" + table())
    print(f"wrote {DOC}")


if __name__ == "__main__":
    main()
