"""Attention: AtLoc's 256x256 channel-affinity matrix per frame, and how peaked and how strong it is; the spatial
attention maps of a network that has them (MS-Transformer's position and orientation decoders), drawn over the
image as saliency is.

AtLoc's non-local block turns the 2048-d feature into 256 "positions" and
softmaxes their affinities row by row (docs/design.md §2). Per frame this reports
the mean row entropy (ln 256 = 5.55 nats for uniform rows, 0 for one-hot),
the mean largest weight per row (1/256 to 1) and the size of the branch's
output against its input, |W(y)| / |x| (0: the block passes the feature
through unchanged). The summaries come from the cached forward pass
(``explain.cache``); matrices are computed for the frames asked for.

A network with spatial attention (the model protocol's ``Features.spatial``:
name -> (B, h, w), summing to 1 over the positions; MS-Transformer's last
decoder layer's cross-attention of the chosen scene's query) gets its maps
upsampled bilinearly to the crop, each divided by its frame's maximum, and
drawn as saliency maps are (``explain.render``), with the entropy of each
map per frame against the uniform map's ln(h w).

    python -m explain.attention --run runs/demo/atloc --seq LOOP1
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path

import cv2

import numpy as np
import pandas as pd
import torch
from matplotlib.colors import LogNorm
from matplotlib.figure import Figure

from atloc.command import Command, add_out_argument, add_progress_argument, add_run_arguments, add_seq_argument
from atloc.errors import AtLocError
from atloc.fileio import atomic_path, write_json_atomic
from atloc.models import ATTENTION_MODELS
from atloc.models.attention import UNIFORM_ROW_ENTROPY, attention_statistics
from atloc.runs import Run, open_run
from explain.cache import (SequenceRef, cached, check_frames, frame_batches, open_sequence, sequence_dir,
                           sequence_features, split_sequences)
from explain.cache_key import cache_key
from explain.render import Display, saliency_panels
from explain.saliency import sequence_images

SUMMARY_COLUMNS = ("row_entropy", "row_max", "branch_ratio")


def check_attention(run: Run) -> None:
    """A one-line error unless the run's network has AtLoc's channel attention block."""
    if run.model_name not in ATTENTION_MODELS:
        raise AtLocError(f"{run.dir.path}: an {run.model_name} run has no channel attention block "
                         f"(models with one: {', '.join(ATTENTION_MODELS)})")


def spatial_names(run: Run) -> tuple[str, ...]:
    """The names of the spatial attention maps of the run's network (empty when it has none)."""
    return tuple(run.model.spatial_attention) if run.model is not None else ()


def check_any_attention(run: Run) -> None:
    """A one-line error unless the run's network has channel or spatial attention."""
    if run.model_name not in ATTENTION_MODELS and not spatial_names(run):
        raise AtLocError(f"{run.dir.path}: an {run.model_name} run has no attention (channel attention: "
                         f"{', '.join(ATTENTION_MODELS)}; spatial attention: ms-transformer)")


def upsampled_maps(maps: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    """(B, h, w) attention weights -> (B, H, W) in [0, 1]: bilinear to the input size, divided by each frame's
    maximum (Grad-CAM's upsampling; the weights' sum to 1 is kept by ``map_entropy`` on the unscaled map)."""
    up = torch.nn.functional.interpolate(maps[:, None].float(), size=size, mode="bilinear", align_corners=False)[:, 0]
    up = up.clamp_min(0)
    return up / up.flatten(1).amax(1).clamp_min(torch.finfo(up.dtype).tiny)[:, None, None]


def map_entropy(maps: torch.Tensor) -> torch.Tensor:
    """(B, h, w) weights summing to 1 -> (B,) entropy in nats (ln(h w) for a uniform map, 0 for one position)."""
    p = maps.flatten(1).double().clamp_min(0)
    p = p / p.sum(1, keepdim=True)
    return -(torch.where(p > 0, p * p.log(), torch.zeros_like(p))).sum(1)


@dataclass
class SpatialMaps:
    """Spatial attention of F frames: their rows, name -> maps (F, S, S) in [0, 1] upsampled to the crop, name ->
    entropy (F,) in nats of the map at its own resolution, name -> the uniform map's entropy ln(h w)."""

    rows: np.ndarray
    maps: dict[str, np.ndarray]
    entropy: dict[str, np.ndarray]
    uniform: dict[str, float]


@torch.no_grad()
def spatial_attention_maps(ref: SequenceRef, frames: list[int] | np.ndarray | None = None,
                           overwrite: bool = False) -> SpatialMaps:
    """The spatial attention of some frames (default 8 spread over the sequence), cached (``SpatialMaps``)."""
    names = spatial_names(ref.run)
    if not names:
        raise AtLocError(f"{ref.run.dir.path}: an {ref.run.model_name} run has no spatial attention")
    rows = check_frames(ref, frames if frames is not None else
                        np.unique(np.linspace(0, len(ref) - 1, min(8, len(ref))).round().astype(int)))

    def compute() -> dict[str, np.ndarray]:
        parts: dict[str, list[np.ndarray]] = {}
        for _, _, x in frame_batches(ref, 16, rows):
            spatial = ref.run.model.eval().forward_features(x).spatial
            for name in names:
                parts.setdefault(f"map_{name}", []).append(upsampled_maps(spatial[name], x.shape[-2:]).numpy())
                parts.setdefault(f"entropy_{name}", []).append(map_entropy(spatial[name]).numpy())
                parts.setdefault(f"cells_{name}", []).append(np.full(len(x), spatial[name][0].numel()))
        out = {k: np.concatenate(v) for k, v in parts.items()}
        return {"rows": rows, **{k: v.astype(np.float16) if k.startswith("map_") else v for k, v in out.items()}}

    key = cache_key(ref, kind="attention", rows=[int(r) for r in rows], spatial=list(names))
    arrays = cached(sequence_dir(ref) / "spatial_attention.npz", key, compute, overwrite)
    return SpatialMaps(arrays["rows"], {n: arrays[f"map_{n}"].astype(np.float32) for n in names},
                       {n: arrays[f"entropy_{n}"].astype(np.float64) for n in names},
                       {n: float(np.log(arrays[f"cells_{n}"][0])) for n in names})


@torch.no_grad()
def batch_statistics(model: torch.nn.Module, images: torch.Tensor) -> dict[str, float]:
    """Mean attention summaries of a model on normalised images (B, 3, H, W), plus the share of rows > 0.9."""
    f = model.eval().forward_features(images)
    if f.attention is None:
        raise AtLocError("this model has no attention block")
    stats = {k: float(v.mean()) for k, v in attention_statistics(f.attention, f.encoder, f.attended).items()}
    stats["rows_over_0.9"] = float((f.attention.double().max(dim=-1).values > 0.9).double().mean())
    return stats


def frame_summaries(ref: SequenceRef, progress: bool = False) -> pd.DataFrame:
    """Per frame: frame, frame_id, the three summaries and the frame's pose errors (from the cache)."""
    check_attention(ref.run)
    feats = sequence_features(ref.run, ref, progress=progress)
    return pd.DataFrame({"frame": np.arange(len(feats)), "frame_id": feats.frame_ids,
                         **{k: feats.arrays[k] for k in SUMMARY_COLUMNS},
                         "t_error_m": feats.t_error_m, "r_error_deg": feats.r_error_deg})


def sequence_summary(frames: pd.DataFrame) -> dict[str, float]:
    """Mean and median of each summary over a sequence's frames."""
    out = {"frames": int(len(frames))}
    for k in SUMMARY_COLUMNS:
        out[f"mean_{k}"] = float(frames[k].mean())
        out[f"median_{k}"] = float(frames[k].median())
    return out


@torch.no_grad()
def attention_matrices(ref: SequenceRef, frames: list[int] | np.ndarray | None = None,
                       overwrite: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """The attention matrices of some frames (default 8 spread over the sequence): (rows (F,), (F, 256, 256))."""
    check_attention(ref.run)
    rows = check_frames(ref, frames if frames is not None else
                        np.unique(np.linspace(0, len(ref) - 1, min(8, len(ref))).round().astype(int)))

    def compute() -> dict[str, np.ndarray]:
        mats = [ref.run.model.forward_features(x).attention.float().numpy()
                for _, _, x in frame_batches(ref, 32, rows)]
        return {"rows": rows, "matrices": np.concatenate(mats).astype(np.float16)}

    key = cache_key(ref, kind="attention", rows=[int(r) for r in rows])
    arrays = cached(sequence_dir(ref) / "attention_matrices.npz", key, compute, overwrite)
    return arrays["rows"], arrays["matrices"].astype(np.float32)


def matrices_figure(rows: np.ndarray, matrices: np.ndarray, title: str = "") -> Figure:
    """The matrices of a few frames side by side, on one log colour scale from their smallest to largest weight."""
    n = len(rows)
    cols = min(4, n)
    fig = Figure(figsize=(3.1 * cols, 3.0 * ((n + cols - 1) // cols) + 0.4), layout="constrained")
    axes = np.atleast_1d(fig.subplots((n + cols - 1) // cols, cols)).ravel()
    floor = max(float(matrices[matrices > 0].min()) if (matrices > 0).any() else 1e-6, 1e-6)
    peak = max(float(matrices.max()), floor * 10)
    image = None
    for ax, r, m in zip(axes, rows, matrices):
        image = ax.imshow(np.maximum(m, floor), norm=LogNorm(floor, peak), cmap="magma", interpolation="nearest")
        ax.set_title(f"frame {int(r)}", fontsize=9)
        ax.set_xticks([])
        ax.set_yticks([])
    for ax in axes[n:]:
        ax.axis("off")
    if image is not None:
        fig.colorbar(image, ax=axes.tolist(), shrink=0.8, label="attention weight")
    if title:
        fig.suptitle(title)
    return fig


def summaries_figure(frames: pd.DataFrame, title: str = "") -> Figure:
    """The three summaries along the sequence, with the position error for reference."""
    fig = Figure(figsize=(9, 6.5), layout="constrained")
    axes = fig.subplots(4, 1, sharex=True)
    axes[0].plot(frames["frame"], frames["row_entropy"])
    axes[0].axhline(UNIFORM_ROW_ENTROPY, color="k", ls="--", lw=0.8, label="uniform rows")
    axes[0].set_ylabel("row entropy\n(nats)")
    axes[0].legend(loc="lower right", fontsize=8)
    axes[1].plot(frames["frame"], frames["row_max"])
    axes[1].set_ylabel("largest weight\nper row")
    axes[2].plot(frames["frame"], frames["branch_ratio"])
    axes[2].set_ylabel("|W(y)| / |x|")
    axes[3].plot(frames["frame"], frames["t_error_m"], color="tab:red")
    axes[3].set_ylabel("position\nerror (m)")
    axes[3].set_xlabel("frame")
    if title:
        fig.suptitle(title)
    return fig


def main(run: Path, seq: list[str] | None = None, frames: list[int] | None = None, checkpoint: str = "auto",
         root: Path | None = None, out: Path | None = None, overwrite: bool = False, progress: bool = True) -> Path:
    """Per-frame CSV, per-sequence JSON, matrices and summaries plots for each sequence; returns the folder."""
    opened = open_run(run, checkpoint, root)
    check_any_attention(opened)
    out = Path(out) if out is not None else opened.dir.path / "explain" / "attention"
    out.mkdir(parents=True, exist_ok=True)
    summary = {}
    names = seq or split_sequences(opened, "test")
    for name in names:
        ref = open_sequence(opened, name)
        if spatial_names(opened):
            summary.setdefault(ref.label, {}).update(write_spatial(ref, out, frames, overwrite))
        if opened.model_name not in ATTENTION_MODELS:
            continue
        table = frame_summaries(ref, progress)
        rows, mats = attention_matrices(ref, frames, overwrite)
        with atomic_path(out / f"frames_{ref.stem}.csv") as tmp:
            table.to_csv(tmp, index=False)
        with atomic_path(out / f"matrices_{ref.stem}.png") as tmp:
            matrices_figure(rows, mats, f"{opened.name}: attention on {ref.label}").savefig(tmp, dpi=100)
        with atomic_path(out / f"summaries_{ref.stem}.png") as tmp:
            summaries_figure(table, f"{opened.name}: attention along {ref.label}").savefig(tmp, dpi=100)
        with atomic_path(out / f"matrices_{ref.stem}.npz") as tmp:
            np.savez_compressed(tmp, rows=rows, matrices=mats.astype(np.float16))
        summary.setdefault(ref.label, {}).update(sequence_summary(table))
        s = summary[ref.label]
        print(f"{ref.label}: row entropy {s['mean_row_entropy']:.2f} of {UNIFORM_ROW_ENTROPY:.2f} nats, "
              f"largest weight per row {s['mean_row_max']:.4f}, |W(y)|/|x| {s['mean_branch_ratio']:.3f} "
              f"({s['frames']} frames)")
    write_json_atomic(out / "summary.json", summary)
    wrote = "per-frame CSVs, matrices (PNG, npz), summaries plots" if opened.model_name in ATTENTION_MODELS else \
        "spatial attention maps (PNG, npz), per-frame entropies (CSV)"
    print(f"wrote {wrote} and summary.json to {out}")
    return out


def write_spatial(ref: SequenceRef, out: Path, frames: list[int] | None, overwrite: bool) -> dict[str, float]:
    """The spatial attention maps of a sequence's frames as saliency panels (PNG), their npz and per-frame
    entropies (CSV); returns the sequence's mean entropy of each map and the uniform map's."""
    got = spatial_attention_maps(ref, frames, overwrite)
    images = sequence_images(ref, got.rows)
    display = Display()
    for name, maps in got.maps.items():
        titles = [[f"{ref.label}, frame {int(r)}: {name} attention ({ref.run.model_name})",
                   f"entropy {got.entropy[name][k]:.2f} of {got.uniform[name]:.2f} nats (uniform); "
                   f"{display.caption()}"] for k, r in enumerate(got.rows)]
        for k, panel in enumerate(saliency_panels(images, maps, display, titles=titles)):
            with atomic_path(out / f"spatial_{name}_{ref.stem}_frame_{int(got.rows[k]):05d}.png") as tmp:
                cv2.imwrite(str(tmp), cv2.cvtColor(panel, cv2.COLOR_RGB2BGR))
    with atomic_path(out / f"spatial_{ref.stem}.npz") as tmp:
        np.savez_compressed(tmp, rows=got.rows, **{n: m.astype(np.float16) for n, m in got.maps.items()})
    table = pd.DataFrame({"frame": got.rows, **{f"entropy_{n}": e for n, e in got.entropy.items()}})
    with atomic_path(out / f"spatial_{ref.stem}.csv") as tmp:
        table.to_csv(tmp, index=False)
    result = {}
    for n in got.maps:
        result[f"mean_entropy_{n}"] = float(got.entropy[n].mean())
        result[f"uniform_entropy_{n}"] = got.uniform[n]
        print(f"{ref.label}: {n} attention entropy {result[f'mean_entropy_{n}']:.2f} of "
              f"{got.uniform[n]:.2f} nats (uniform), {len(got.rows)} frames")
    return result


def add_flags(parser: argparse.ArgumentParser) -> None:
    """The command's flags, one to one with ``main``'s parameters."""
    add_run_arguments(parser)
    add_seq_argument(parser, many=True, default="the test split's")
    parser.add_argument("--frames", type=int, nargs="+", default=None,
                        help="frames whose matrices to save (default: 8 spread over each sequence)")
    add_out_argument(parser, "RUN/explain/attention")
    parser.add_argument("--overwrite", action="store_true", help="recompute the cached matrices")
    add_progress_argument(parser)

COMMAND = Command(main, add_flags)


if __name__ == "__main__":
    COMMAND.run_as_main()
