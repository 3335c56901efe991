"""What importing a module costs here: each one in a fresh interpreter, best of N, with the machine it ran on.

    python scripts/import_costs.py                      # the heavy third-party modules, the parts the code uses
    python scripts/import_costs.py atloc.runs.open      # any module
    python scripts/import_costs.py atloc.runs.open@atloc.runs.config   # after another is already imported
    python scripts/import_costs.py skimage.metrics:structural_similarity  # and the first use of a name
    python scripts/import_costs.py --repeat 5 --python  # a dict literal for tests/test_deferred_imports.py

A cost is the wall time of ``import_module(NAME)`` alone (interpreter start-up not counted; the modules after
``@``, comma-separated, are imported first and not timed), the best of ``--repeat`` fresh interpreters, so it is
what the first import costs a process that has not paid for any of it yet. The numbers quoted in
``tests/test_deferred_imports.py`` (``IMPORT_COSTS``) and ``tests/test_layers.py`` (``DYNAMIC_IMPORTS``) come
from this script; rerun it on the machine you quote.
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: The heavy third-party modules that in-function imports in this project are there to avoid.
HEAVY = ("torch", "torchvision", "matplotlib.pyplot", "cv2", "rerun", "viser", "streamlit", "sklearn", "umap",
         "captum", "pandas", "scipy", "skimage", "efficientnet_pytorch", "quantus")
#: Their parts, and the other libraries, that the code imports (inside functions or at the top of a module).
PARTS = ("numpy", "PIL.Image", "tqdm", "matplotlib", "matplotlib.figure", "matplotlib.backends.backend_agg",
         "captum.attr", "captum.metrics", "scipy.ndimage", "scipy.spatial.transform", "scipy.stats",
         "skimage.data:astronaut", "skimage.feature:hog",
         "skimage.metrics:structural_similarity", "sklearn.manifold", "sklearn.metrics",
         "sklearn.neighbors", "colour_demosaicing", "plotly.graph_objects", "altair", "rerun.blueprint")
#: The packages worth naming when an import brings them in.
NOTABLE = {m.partition(".")[0] for m in HEAVY + PARTS} | {"numba"}
TIMER = """\
import importlib, sys, time
for name in sys.argv[2:]:
    importlib.import_module(name)
before = {m.partition(".")[0] for m in sys.modules}
name, _, attribute = sys.argv[1].partition(":")
t = time.perf_counter()
module = importlib.import_module(name)
if attribute:  # a package that loads its parts lazily (skimage) pays on first use
    getattr(module, attribute)
seconds = time.perf_counter() - t
print(" ".join(sorted({m.partition(".")[0] for m in sys.modules} - before)))
print(seconds)
"""


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def machine() -> str:
    load = " ".join(f"{x:.2f}" for x in os.getloadavg()) if hasattr(os, "getloadavg") else "?"
    return (f"{cpu_model()}, {os.cpu_count()} logical CPUs, load average {load}; "
            f"Python {platform.python_version()}")


def import_seconds(name: str, after: tuple[str, ...] = (), repeat: int = 3) -> tuple[list[float], set[str]] | str:
    """The seconds each of ``repeat`` fresh interpreters took to import ``name`` (after ``after``) and the
    top-level packages that import brought in, or the error."""
    env = {**os.environ, "MPLBACKEND": "Agg", "RERUN_ANALYTICS": "off",
           "PYTHONPATH": os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH", "")]))}
    times, new = [], set()
    for _ in range(repeat):
        out = subprocess.run([sys.executable, "-c", TIMER, name, *after], capture_output=True, text=True,
                             cwd=ROOT, env=env)
        if out.returncode:
            lines = out.stderr.strip().splitlines()
            return lines[-1] if lines else f"exit status {out.returncode}"
        *_, packages, seconds = out.stdout.splitlines()
        times.append(float(seconds))
        new = set(packages.split())
    return times, new


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("modules", nargs="*", default=list(HEAVY + PARTS), help="NAME, NAME:ATTRIBUTE (timing "
                        "its first use too), either with @FIRST,SECOND "
                        "(default: the heavy third-party modules, then the parts of them the code imports)")
    parser.add_argument("--repeat", type=int, default=3, help="fresh interpreters per module (default 3)")
    parser.add_argument("--python", action="store_true", help="print a dict literal (name -> 'N ms') instead")
    args = parser.parse_args(argv)
    print(f"# {machine()}; best of {args.repeat}")
    rows = []
    for spec in args.modules:
        name, _, after = spec.partition("@")
        result = import_seconds(name, tuple(a for a in after.split(",") if a), args.repeat)
        if isinstance(result, str):
            rows.append((spec, None, result))
        else:
            times, new = result
            heavy = sorted(new & NOTABLE)
            rows.append((spec, min(times) * 1000, " ".join(f"{t * 1000:.0f}" for t in times)
                         + (f"; brings in {', '.join(heavy)}" if heavy else "")))
        if not args.python:
            spec_, best, detail = rows[-1]
            print(f"{spec_:<45} {'failed' if best is None else f'{best:7.0f} ms'}   ({detail})", flush=True)
    if args.python:
        for spec, best, detail in rows:
            print(f"    {spec!r}: {'None' if best is None else repr(f'{best:.0f} ms')},"
                  + ("" if best is not None else f"  # {detail}"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
