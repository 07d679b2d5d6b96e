"""Benchmark instances: the suites, sizes, named fields and ASCII files ``--instances`` takes."""

from __future__ import annotations

import hashlib
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from agri_gym.field import Field

#: The two irregular fields of ``--quick`` (obstacles + a non-corner start; a free track).
QUICK_IRREGULAR: tuple[str, ...] = ("orchard-5x5", "track-5x6")


@dataclass(frozen=True)
class Instance:
    """A benchmark field and the suite it belongs to (``paper``, ``irregular`` or ``custom``)."""

    name: str
    suite: str
    field: Field

    @property
    def fingerprint(self) -> str:
        """A short hash of the field itself (so a renamed or redrawn field is not confused)."""
        return fingerprint(self.field)


def fingerprint(fld: Field) -> str:
    """12 hex digits identifying a field's cells, start, cell width and drone speed."""
    text = f"{fld.to_ascii()}|{fld.cell_width_m!r}|{fld.drone.speed_mps!r}"
    return hashlib.sha1(text.encode()).hexdigest()[:12]


_SIZE_LIKE = re.compile(r"^\s*\d*\s*[xX]\s*\d*\s*$")


def _looks_like_size(token: str) -> bool:
    return bool(_SIZE_LIKE.match(token))


def field_from_token(token: str) -> Instance:
    """One field from a CLI token: a size (``6x6``), a suite name or an ASCII drawing file.

    Raises:
        ValueError: a malformed size, an unreadable or malformed file, or an unknown name.
    """
    from agri_gym.generators import irregular_suite, parse_size

    token = token.strip()
    if _looks_like_size(token):
        rows, cols = parse_size(token)
        name = f"{rows}x{cols}"
        suite_name = "paper" if (rows, cols) in _paper_sizes() else "custom"
        return Instance(name, suite_name, Field.rectangle(rows, cols, name=name))
    suite = {f.name: f for f in irregular_suite()}
    if token in suite:
        return Instance(token, "irregular", suite[token])
    path = Path(token)
    if path.is_file():
        try:
            text = path.read_text()
        except (OSError, UnicodeDecodeError) as exc:
            raise ValueError(f"cannot read field file {token!r}: {exc}") from None
        try:
            fld = Field.from_ascii(text, name=path.stem)
        except ValueError as exc:
            raise ValueError(f"field file {token!r}: {exc}") from None
        return Instance(path.stem, "custom", fld)
    raise ValueError(
        f"unknown instance {token!r}: use 'paper', 'irregular', a size like '6x6', an irregular "
        f"suite name ({', '.join(suite)}) or the path of an ASCII field file"
    )


def _paper_sizes() -> tuple[tuple[int, int], ...]:
    from agri_gym.generators import PAPER_SIZES

    return PAPER_SIZES


def resolve_instances(tokens: Sequence[str] | None, *, quick: bool = False) -> list[Instance]:
    """Instances for ``--instances``: ``paper``, ``irregular``, sizes, suite names or files.

    The default is every paper rectangle and the whole irregular suite (``--quick``: the paper
    rectangles and two irregular fields).
    """
    from agri_gym.generators import irregular_suite, paper_instances

    if not tokens:
        tokens = ["paper", *QUICK_IRREGULAR] if quick else ["paper", "irregular"]
    out: list[Instance] = []
    for token in tokens:
        token = token.strip()
        if token == "paper":
            found = [Instance(f.name, "paper", f) for f in paper_instances()]
        elif token == "irregular":
            found = [Instance(f.name, "irregular", f) for f in irregular_suite()]
        else:
            found = [field_from_token(token)]
        for inst in found:
            same = next((o for o in out if o.name == inst.name), None)
            if same is None:
                out.append(inst)
            elif same.fingerprint != inst.fingerprint:
                raise ValueError(
                    f"two different fields are both named {inst.name!r}; rename one file"
                )
    return out
