"""Which runs the app may show: run folders under its runs folder, opened through ``atloc.runs``.

The app reads only under its runs folder: a run is named by its path
relative to that folder, and a name that leaves it (``../../etc``, an
absolute path, a symlink pointing out) is refused.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from atloc.errors import AtLocError
from atloc.runs import Run, open_run

#: How deep below the runs folder run directories are looked for (``runs/demo/atloc`` is 2).
MAX_DEPTH = 3


def default_runs_folder(argv: list[str], environ: dict | os._Environ = os.environ) -> Path:
    """``--runs DIR`` after ``streamlit run app/main.py --``, else ``$ATLOC_APP_RUNS``, else ``runs``."""
    if "--runs" in argv:
        i = argv.index("--runs")
        if i + 1 >= len(argv):
            raise AtLocError("--runs needs a folder")
        return Path(argv[i + 1])
    return Path(environ.get("ATLOC_APP_RUNS", "runs"))


def reachable_from_other_machines(address: str | None) -> bool:
    """Whether a server bound to ``address`` (streamlit's ``server.address``) answers other machines; unset
    binds every interface."""
    return not address or not (address == "localhost" or address == "::1" or address.startswith("127."))


def find_runs(folder: Path) -> list[str]:
    """Names (paths relative to ``folder``, with /) of the run directories under it (config.json + stats.json)."""
    folder = Path(folder)
    if not folder.is_dir():
        return []
    found = []
    for config in sorted(folder.rglob("config.json")):
        rel = config.parent.relative_to(folder)
        if len(rel.parts) <= MAX_DEPTH and (config.parent / "stats.json").is_file():
            found.append(rel.as_posix())
    return found


def resolve_run(folder: Path, name: str) -> Path:
    """The directory of run ``name`` inside ``folder``; AtLocError for a name that leaves the folder."""
    base = Path(folder).resolve()
    if not name or Path(name).is_absolute():
        raise AtLocError(f"run {name!r}: give a run name inside {base}")
    path = (base / name).resolve()
    if path != base and base not in path.parents:
        raise AtLocError(f"run {name!r}: outside the runs folder {base}; refused")
    if not path.is_dir():
        raise AtLocError(f"run {name!r}: no such run in {base}")
    return path


@dataclass
class OpenedRun:
    """A run the app opened, or the one-line reason it could not."""

    name: str
    run: Run | None
    error: str | None


def open_app_run(folder: Path, name: str) -> OpenedRun:
    """Open run ``name`` of ``folder``; a broken run (no checkpoint, moved data) comes back with its error."""
    try:
        return OpenedRun(name, open_run(resolve_run(folder, name)), None)
    except AtLocError as exc:
        return OpenedRun(name, None, str(exc))
