"""docs/messages.md and the schemas of shared/messages.py say the same thing.

The page lists every key under a ``### `key` `` heading followed by a field table
(field | type | unit | schema | meaning). For keys with a schema, the fields marked
``required``/``optional`` must be exactly the schema's fields, with the schema's kind,
shape, nullability and optionality; fields marked ``not declared`` (published, passed
through unchecked) must not be in the schema. The header table must match ``HEADER`` and
the free-form headings ``FREE_FORM_PREFIXES``. So neither side can change alone.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import NamedTuple

import pytest

from shared import messages

DOC = Path(__file__).resolve().parents[2] / "docs" / "messages.md"
HEADING = re.compile(r"^#{2,3}\s+(.*)$")
KEY_HEADING = re.compile(r"^`([^`]+)`$")
SCHEMA_MARKS = ("required", "optional", "not declared")


class DocField(NamedTuple):
    type: str
    mark: str
    line: int


def _cells(line: str) -> list[str]:
    """The cells of a Markdown table row; ``\\|`` inside a cell is a literal bar."""
    return [c.strip().replace("\\|", "|") for c in re.split(r"(?<!\\)\|", line.strip().strip("|"))]


def parse_sections(text: str) -> dict[str, dict[str, DocField]]:
    """Heading text (the key without backticks, or the raw heading) -> its first field table."""
    sections: dict[str, dict[str, DocField]] = {}
    current: str | None = None
    header: list[str] | None = None
    for number, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        m = HEADING.match(line)
        if m:
            title = m.group(1).strip()
            km = KEY_HEADING.match(title)
            current = km.group(1) if km else title
            if current in sections:
                raise AssertionError(f"docs/messages.md:{number}: heading {title!r} appears twice")
            sections[current] = {}
            header = None
            continue
        if not line.startswith("|"):
            if header is not None:
                current = None  # the table ended: only a section's first table is its field table
            header = None
            continue
        if current is None:
            continue
        cells = _cells(line)
        if header is None:
            header = [c.lower() for c in cells]
            continue
        if set("".join(cells)) <= set("-: "):
            continue  # the |---| separator
        if header[:2] != ["field", "type"] or "schema" not in header:
            continue  # not a field table (e.g. the telemetry key list)
        row = dict(zip(header, cells))
        fm = re.fullmatch(r"`([^`]+)`", row["field"])
        if fm is None:
            raise AssertionError(f"docs/messages.md:{number}: field cell {row['field']!r} is not `name`")
        name = fm.group(1)
        if name in sections[current]:
            raise AssertionError(f"docs/messages.md:{number}: {current}.{name} listed twice")
        sections[current][name] = DocField(row["type"], row["schema"], number)
    return sections


def doc_type(spec: messages.Field) -> str:
    """How the page writes a schema field's type: ``float``, ``array[3×3]``, ``str or null``…"""
    if spec.kind == "array":
        dims = "×".join("N" if d == -1 else str(d) for d in spec.shape)
        text = f"array[{dims}]"
    else:
        text = spec.kind
    return f"{text} or null" if spec.nullable else text


@pytest.fixture(scope="module")
def sections() -> dict[str, dict[str, DocField]]:
    return parse_sections(DOC.read_text(encoding="utf-8"))


def _check_table(where: str, documented: dict[str, DocField], schema: dict[str, messages.Field]) -> list[str]:
    problems = []
    for name, f in documented.items():
        if f.mark not in SCHEMA_MARKS:
            problems.append(f"line {f.line}: {where}.{name}: schema column {f.mark!r} is not one of {SCHEMA_MARKS}")
    declared = {n for n, f in documented.items() if f.mark != "not declared"}
    for name in sorted(set(schema) - declared):
        if name in documented:
            problems.append(f"{where}.{name} is in the schema now: mark it required/optional (line {documented[name].line})")
        else:
            problems.append(f"{where}.{name} is in the schema but not in docs/messages.md")
    for name in sorted(declared - set(schema)):
        problems.append(f"line {documented[name].line}: {where}.{name} is documented as in the schema, "
                        "but the schema has no such field (mark it 'not declared' or add it to the schema)")
    for name in sorted(declared & set(schema)):
        spec, f = schema[name], documented[name]
        if f.type != doc_type(spec):
            problems.append(f"line {f.line}: {where}.{name}: type {f.type!r}, the schema says {doc_type(spec)!r}")
        mark = "optional" if spec.optional else "required"
        if f.mark != mark:
            problems.append(f"line {f.line}: {where}.{name}: marked {f.mark!r}, the schema says {mark!r}")
    return problems


def test_every_schema_key_has_a_section_and_every_key_section_a_schema(sections):
    documented = {k for k in sections if "/" in k or k == "clock"}
    fixed = {k for k in documented if "<" not in k}
    assert sorted(set(messages.SCHEMAS) - fixed) == [], "keys with a schema missing from docs/messages.md"
    assert sorted(fixed - set(messages.SCHEMAS)) == [], "keys in docs/messages.md without a schema"


@pytest.mark.parametrize("key", sorted(messages.SCHEMAS))
def test_the_fields_of_a_key_match_its_schema(sections, key):
    assert sections.get(key), f"docs/messages.md has no field table under ### `{key}`"
    problems = _check_table(key, sections[key], messages.SCHEMAS[key])
    assert not problems, "\n".join(problems)


def test_the_header_table_matches_the_header_schema(sections):
    tables = [v for k, v in sections.items() if k.lower().startswith("header")]
    assert len(tables) == 1, "docs/messages.md needs exactly one "## Header" section"
    problems = _check_table("header", tables[0], messages.HEADER)
    assert not problems, "\n".join(problems)


def test_free_form_headings_match_the_free_form_prefixes(sections):
    free = {k.split("<", 1)[0] for k in sections if "<" in k}
    assert free == set(messages.FREE_FORM_PREFIXES)


def test_the_parser_sees_a_drift():
    """The checks above can fail: a field dropped, retyped or unmarked in the page is reported."""
    page = DOC.read_text(encoding="utf-8")
    schema = messages.SCHEMAS["sensor/odom"]
    dropped = parse_sections(page.replace("| `pitch` | float | rad | required |", "", 1))
    assert any("pitch" in p for p in _check_table("sensor/odom", dropped["sensor/odom"], schema))
    retyped = parse_sections(page.replace("| `pitch` | float | rad | required |", "| `pitch` | int | rad | required |", 1))
    assert any("type" in p for p in _check_table("sensor/odom", retyped["sensor/odom"], schema))
    extra = dict(schema, spin=messages.Field("float"))
    assert any("spin" in p for p in _check_table("sensor/odom", parse_sections(page)["sensor/odom"], extra))
