"""Tables in the docs generated from result files: each lies between two marker lines
naming it, so a script can rewrite it and a test can check it is what the files give."""

from __future__ import annotations

from pathlib import Path

#: the docs folder
DOCS = Path(__file__).resolve().parents[1] / "docs"


def markers(name: str) -> tuple[str, str]:
    """The lines before and after the generated table ``name``."""
    return (
        f"<!-- generated table {name}: do not edit, rerun its command -->",
        f"<!-- end of generated table {name} -->",
    )


def with_table(markdown: str, name: str, rows: list[str]) -> str:
    """``markdown`` with the lines between table ``name``'s markers replaced by ``rows``.

    :raises ValueError: if ``markdown`` lacks the markers
    """
    begin, end = markers(name)
    if begin not in markdown or end not in markdown:
        raise ValueError(f"no {begin!r} ... {end!r} lines to put table {name!r} between")
    head, rest = markdown.split(begin, 1)
    _, tail = rest.split(end, 1)
    return head + begin + "\n" + "\n".join(rows) + "\n" + end + tail


def write_table(doc: Path, name: str, rows: list[str]) -> None:
    """Rewrite table ``name`` in ``doc``."""
    doc.write_text(with_table(doc.read_text(), name, rows))
