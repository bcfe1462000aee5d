"""docs/operators.md has a provenance for every operator parameter, matching the model."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

from pydantic import BaseModel

from ocu_server.operators.params import OperatorParams

DOC = Path(__file__).parents[1] / "docs" / "operators.md"
KINDS = ("method", "cited", "assumption")


def _leaves(model: type[BaseModel], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for name, f in model.model_fields.items():
        a = f.annotation
        if isinstance(a, type) and issubclass(a, BaseModel):
            out.update(_leaves(a, f"{prefix}{name}."))
        else:
            out[f"{prefix}{name}"] = f.default
    return out


def _table() -> dict[str, tuple[str, str]]:
    text = DOC.read_text(encoding="utf-8")
    section = text.split("## Parameters (`OperatorParams`), defaults and provenance", 1)[1]
    section = section.split("\n### ", 1)[0]
    rows: dict[str, tuple[str, str]] = {}
    for line in section.splitlines():
        m = re.match(r"^\| `([a-z_.]+)` \| ([^|]+) \| [^|]+ \| ([^|]+) \| [^|]+ \|$", line)
        if m:
            rows[m.group(1)] = (m.group(2).strip(), m.group(3).strip())
    return rows


def test_every_parameter_has_a_row_with_its_default_and_a_provenance() -> None:
    fields = _leaves(OperatorParams)
    rows = _table()
    assert set(rows) == set(fields), (set(fields) ^ set(rows))
    for path, default in fields.items():
        doc_default, prov = rows[path]
        if isinstance(default, bool | str):
            assert doc_default == str(default), path
        else:
            assert float(doc_default) == float(default), path
        assert prov.startswith(KINDS), f"{path}: provenance {prov!r}"
        assert "result" not in prov.lower(), f"{path}: a provenance may not be a result"
        if "cited" in prov:
            assert re.search(r"[A-Z][a-z]+.* (19|20)\d\d", prov), f"{path}: no reference"


def test_cited_works_are_in_the_reference_list() -> None:
    text = DOC.read_text(encoding="utf-8")
    refs = text.split("### References", 1)[1].split("\n## ", 1)[0]
    for _, prov in _table().values():
        for author, year in re.findall(r"([A-Z][a-z]+)(?: & [A-Z][a-z]+| et al\.)?(?:, "
                                       r"[A-Z][a-z]+ & [A-Z][a-z]+)? ((?:19|20)\d\d)", prov):
            assert re.search(rf"{author}, .*\({year}\)", refs, re.S) or \
                re.search(rf"{author}.*\({year}", refs), f"{author} {year} not in References"
