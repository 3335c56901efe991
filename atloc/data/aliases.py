"""Sequence names the papers use, and the published train/test splits (docs/design.md §4).

RobotCar papers name their test sequences LOOP1, LOOP2, FULL1, FULL2; the
folders on disk are named by date. A generated dataset declares its own
aliases in ``atloc_dataset.json`` (``DatasetMetadata.aliases``), e.g.
``LOOP1 -> <its own test sequence folder>``; those take precedence over the
paper's, so the same split definitions work on real and generated data.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping

#: RobotCar test sequences by the names used in the MapNet/AtLoc papers.
PAPER_ALIASES: dict[str, str] = {
    "LOOP1": "2014-06-23-15-41-25",
    "LOOP2": "2014-06-23-15-36-04",
    "FULL1": "2014-12-09-13-21-02",
    "FULL2": "2014-12-12-10-45-15",
}

#: RobotCar paper splits: scene -> split -> sequence names (aliases allowed).
PAPER_SPLITS: dict[str, dict[str, list[str]]] = {
    "loop": {
        "train": ["2014-06-26-08-53-56", "2014-06-26-09-24-58"],
        "test": ["LOOP1", "LOOP2"],
    },
    "full": {
        "train": ["2014-11-28-12-07-13", "2014-12-02-15-30-08"],
        "test": ["FULL1", "FULL2"],
    },
}

#: The official 7-Scenes splits: scene -> split -> sequence numbers (``seq-NN`` folders).
SEVENSCENES_SPLITS: dict[str, dict[str, list[int]]] = {
    "chess": {"train": [1, 2, 4, 6], "test": [3, 5]},
    "fire": {"train": [1, 2], "test": [3, 4]},
    "heads": {"train": [2], "test": [1]},
    "office": {"train": [1, 3, 4, 5, 8, 10], "test": [2, 6, 7, 9]},
    "pumpkin": {"train": [2, 3, 6, 8], "test": [1, 7]},
    "redkitchen": {"train": [1, 2, 5, 7, 8, 11, 13], "test": [3, 4, 6, 12, 14]},
    "stairs": {"train": [2, 3, 5, 6], "test": [1, 4]},
}

SPLITS: tuple[str, ...] = ("train", "test")


def merged_aliases(aliases: Mapping[str, str] | None, paper: Mapping[str, str] = PAPER_ALIASES) -> dict[str, str]:
    """The alias table in effect: the paper's, overridden by the dataset's own."""
    return {**paper, **(aliases or {})}


def resolve_sequences(
    names: Iterable[str],
    aliases: Mapping[str, str] | None = None,
    paper: Mapping[str, str] = PAPER_ALIASES,
) -> list[str]:
    """Map sequence names or aliases to folder names, order kept.

    ``aliases`` (declared by the dataset) win over ``paper``. Alias lookup is
    exact first, then case-insensitive (``loop1`` works). Names that are no
    alias pass through unchanged: they are folder names, whose existence the
    reader checks.
    """
    table = merged_aliases(aliases, paper)
    folded = {k.upper(): v for k, v in table.items()}
    out = []
    for name in names:
        name = str(name).strip()
        out.append(table.get(name, folded.get(name.upper(), name)))
    return out


def alias_of(folder: str, aliases: Mapping[str, str] | None) -> str | None:
    """The alias naming sequence folder ``folder`` in an alias table (alias -> folder), or None."""
    for alias, target in (aliases or {}).items():
        if target == folder:
            return alias
    return None


def sequence_label(folder: str, aliases: Mapping[str, str] | None = None) -> str:
    """``LOOP1 (2014-06-23-15-41-25)`` for a sequence with an alias, else the folder name: for tables and titles."""
    alias = alias_of(folder, aliases)
    return f"{alias} ({folder})" if alias and alias != folder else folder


def sequence_stem(folder: str, aliases: Mapping[str, str] | None = None) -> str:
    """``LOOP1_2014-06-23-15-41-25`` for a sequence with an alias, else the folder name: for file names."""
    alias = alias_of(folder, aliases)
    return f"{alias}_{folder}" if alias and alias != folder else folder


def sequence_of_stem(stem: str, aliases: Mapping[str, str] | None = None) -> str:
    """The sequence folder a file stem of ``sequence_stem`` names: ``LOOP1_2014-06-23-15-41-25`` ->
    ``2014-06-23-15-41-25`` (when LOOP1 is that folder's alias), else the stem itself.

    >>> sequence_of_stem(sequence_stem("2014-06-23", {"LOOP1": "2014-06-23"}), {"LOOP1": "2014-06-23"})
    '2014-06-23'
    >>> sequence_of_stem("seq-03", {"LOOP1": "2014-06-23"})
    'seq-03'
    """
    alias, _, rest = stem.partition("_")
    return rest if rest and (aliases or {}).get(alias) == rest else stem
