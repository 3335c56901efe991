"""docs/img/demo_curve.png: the demo recipe's ratio against images per model, from accuracy-study results.

Each ``--study LABEL=PATH`` is a ``study.json`` that ``benchmarks/accuracy_study.py`` wrote; every model in it
is drawn as one line (mean ± std over its seeds, each seed as a dot), labelled ``LABEL``.

    python scripts/demo_curve.py --study "paper init=/tmp/curve/study.json" \\
        --study "identity init=/tmp/curve-id/study.json" --out docs/img/demo_curve.png
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from atloc.demo.defaults import TARGET_RATIO
from atloc.fileio import atomic_path


def main(studies: list[tuple[str, Path]], out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.8), dpi=110)
    cpus = set()
    for label, path in studies:
        study = json.loads(Path(path).read_text())
        cpus.add(study["cpu"])
        for model in study["models"]:
            cells = sorted((c for k, c in study["summary"].items() if k.split("/")[0] == model),
                           key=lambda c: c["images"])
            x = [c["images"] for c in cells]
            line = ax.errorbar(x, [c["ratio_mean"] for c in cells], yerr=[c["ratio_std"] for c in cells],
                               marker="o", capsize=3, label=label if len(study["models"]) == 1 else f"{label} {model}")
            for c in cells:
                ax.scatter([c["images"]] * len(c["ratios"]), c["ratios"], s=10, color=line[0].get_color(),
                           alpha=0.5)
    ax.axhline(TARGET_RATIO, color="k", ls="--", lw=1, label=f"target {TARGET_RATIO}")
    ax.set_xlabel("images trained per model")
    ax.set_ylabel("median error / mean-position baseline")
    ax.set_title(f"demo recipe, LOOP1+LOOP2, 3 seeds; {', '.join(sorted(cpus))}", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    with atomic_path(out) as tmp:
        fig.savefig(tmp)
    plt.close(fig)
    print(f"wrote {out}")


def _study(text: str) -> tuple[str, Path]:
    label, sep, path = text.partition("=")
    if not sep or not label or not path:
        raise argparse.ArgumentTypeError(f"{text!r}: expected LABEL=PATH")
    return label, Path(path)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--study", type=_study, action="append", required=True)
    parser.add_argument("--out", type=Path, default=Path("docs/img/demo_curve.png"))
    a = parser.parse_args()
    main(a.study, a.out)
