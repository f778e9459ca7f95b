"""The generated file list of a reports folder: every file a `deepsight.reports` run wrote,
with the command, commit and date that made it, kept between two markers in the folder's
README.md (the prose around them is the authors'). Entries of tables not written this
time stay as they were, so the list always says where each file came from.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

from deepsight.atomic import write_text_atomic

BEGIN, END = "<!-- files: written by python -m deepsight.reports -->", "<!-- /files -->"
HEADER = "| file | table | command | commit | date |\n|---|---|---|---|---|"


def _rows(block: str) -> dict[str, str]:
    """file name -> its table line, from an existing block."""
    out = {}
    for line in block.splitlines():
        m = re.match(r"\| `([^`]+)` \|", line)
        if m:
            out[m.group(1)] = line
    return out


def update_index(out: Path, written: dict[str, list[Path]], command: str, git: dict[str, Any], date: str) -> Path:
    """Put `written` ({table: files}) into <out>/README.md's file list; returns the README."""
    readme = Path(out) / "README.md"
    text = readme.read_text() if readme.is_file() else "# reports/\n\nGenerated tables and figures.\n"
    start, end = text.find(BEGIN), text.find(END)
    old = text[start + len(BEGIN):end] if 0 <= start < end else ""
    rows = _rows(old)
    commit = f"{git.get('commit', 'unknown')[:12]}{' (dirty)' if git.get('dirty') else ''}"
    for table, files in written.items():
        for f in files:
            rows[f.name] = f"| `{f.name}` | {table} | `{command}` | {commit} | {date} |"
    block = f"{BEGIN}\n{HEADER}\n" + "\n".join(rows[k] for k in sorted(rows)) + f"\n{END}"
    text = text[:start] + block + text[end + len(END):] if 0 <= start < end else text.rstrip() + "\n\n" + block + "\n"
    write_text_atomic(readme, text)
    return readme
