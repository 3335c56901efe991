"""A run's predictions and its metrics, under a protocol (docs/design.md §6).

``predict`` runs a model over a loader; ``evaluate_run`` opens a run, predicts its frames, scores them under each
ground truth (``atloc.ground_truths``) with ``atloc.pose_metrics`` and writes metrics.json, the per-frame
predictions and the trajectory plots; ``--protocol`` scores an imported run as its source did.
"""

from __future__ import annotations

import logging
import time
from concurrent.futures import Executor
from pathlib import Path
from typing import Sequence as Seq

import numpy as np
import torch
from torch import nn
from torch.utils.data import DataLoader
from tqdm import tqdm

from atloc.data.formats import dataset_format
from atloc.data.pairing import RELEASE_SHIFTS, paired_index, release_shifts
from atloc.data.transforms import ImageNormalizer
from atloc.errors import AtLocError
from atloc.fileio import file_digest, write_json_atomic
from atloc.ground_truths import open_ground_truths, score
from atloc.memory import reuse_freed_memory
from atloc.models import describe_family
from atloc.models.attention import ATTENTION_SUMMARIES, attention_statistics
from atloc.plots import plot_trajectory
from atloc.pose_metrics import FramePoses
from atloc.precision import autocast, default_device, resolve_precision
from atloc.runs import open_run
from atloc.runs.data import eval_loader
from atloc.runs.predictions import write_predictions_csv
from atloc.runs.release_import import protocol_sequences, read_import, release_caveats
from atloc.side_executor import InlineExecutor, result_of
from atloc.standard_tables import RECALL_RULE, Threshold, paper_table, recall_thresholds

log = logging.getLogger(__name__)


def predict(model: nn.Module, loader: DataLoader, normalizer: ImageNormalizer, precision: str,
            device: torch.device, progress: bool = False, desc: str = "predicting",
            timing: dict[str, float] | None = None) -> np.ndarray:
    """Network outputs for every sample of ``loader``, in order. -> (N, 6) float32, normalised units.

    ``timing``: gets ``forward``, the seconds spent normalising the batches and in the model (its outputs
    on the CPU), not in the loader."""
    return _predict(model, loader, normalizer, precision, device, progress, desc, attention=False,
                    timing=timing)[0]


def predict_with_attention(model: nn.Module, loader: DataLoader, normalizer: ImageNormalizer, precision: str,
                           device: torch.device, progress: bool = False, desc: str = "predicting"
                           ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Outputs (N, 6) as ``predict`` and, from the same forward pass, the attention's per-frame summaries
    (``attention_statistics``: row_entropy, row_max, branch_ratio, each (N,) float64).

    Raises ValueError for a model without an attention block.
    """
    return _predict(model, loader, normalizer, precision, device, progress, desc, attention=True)


@torch.no_grad()
def _predict(model: nn.Module, loader: DataLoader, normalizer: ImageNormalizer, precision: str,
             device: torch.device, progress: bool, desc: str, attention: bool,
             timing: dict[str, float] | None = None) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    was_training = model.training
    model.eval()
    out, stats, forward_s = [], [], 0.0
    for batch in tqdm(loader, disable=not progress, desc=desc, unit="batch", leave=False):
        started = time.perf_counter()
        x = normalizer(batch["image"].to(device, non_blocking=True))
        with autocast(precision, device):
            if not attention:
                out.append(model(x).float().cpu())
                forward_s += time.perf_counter() - started
                continue
            f = model.forward_features(x)
            if f.attention is None:
                raise ValueError(f"{describe_family(model)} has no attention block")
            out.append(model.pose_from_features(f.attended).float().cpu())
        stats.append({k: v.cpu() for k, v in attention_statistics(f.attention, f.encoder, f.attended).items()})
        forward_s += time.perf_counter() - started
    model.train(was_training)
    if timing is not None:
        timing["forward"] = forward_s
    outputs = torch.cat(out).numpy() if out else np.zeros((0, 6), np.float32)
    if not attention:
        return outputs, {}
    return outputs, {k: torch.cat([s[k] for s in stats]).numpy() if stats else np.zeros(0) for k in ATTENTION_SUMMARIES}


#: ``--protocol``: ``own``, this project's (the run's ground truth, each pose with its own image); ``release``,
#: as the original release scored its models (its RobotCar ground truth, its image-pose pairing and its own split
#: files, comments honoured); ``geomapnet``, as NVlabs/geomapnet's eval.py scored PoseNet and MapNet (the same
#: RobotCar ground truth and pairing, its loader being the release's, geomapnet's split files, and the whole
#: resized image: no crop); ``ms-transformer``, as MS-Transformer's main.py tested (the run's own crop, which is its
#: Resize(256) + CenterCrop(224), the scene's poses, its two errors). The default for an imported run is its
#: ``import.json``'s.
PROTOCOLS = ("own", "release", "geomapnet", "ms-transformer")
#: What this project's own protocol uses, for saying where another differs.
OWN_PROTOCOL = {"ground truth": "sdk", "pairing": "exact", "test-time preprocessing": "atloc"}
#: The protocols of another code base, and how its caveats name it (``unlike_<protocol>`` in metrics.json).
PROTOCOL_SOURCES = {"release": "the release", "geomapnet": "geomapnet", "ms-transformer": "MS-Transformer"}
#: The protocols that show the network the whole resized image instead of the run's square centre crop.
WHOLE_IMAGE_PROTOCOLS = ("geomapnet",)


def protocol_settings(protocol: str, kind: str, run_ground_truth: str, preprocess: str,
                      ground_truth: str | None = None, pairing: str | None = None
                      ) -> tuple[str | None, str, dict[str, str]]:
    """(the ground truth to score against or None for the run's, the pairing, what differs from the own
    protocol: setting -> value) of ``protocol``; explicit ``ground_truth`` / ``pairing`` win."""
    if protocol not in PROTOCOLS:
        raise AtLocError(f"--protocol {protocol}: must be one of {', '.join(PROTOCOLS)}")
    imported = protocol in PROTOCOL_SOURCES  # the release's RobotCar loader, which geomapnet's is line for line
    fmt = dataset_format(kind)
    if ground_truth is None and imported and "release" in fmt.ground_truths:  # RobotCar's release ground truth
        ground_truth = "release"
    pairing = pairing or ("release" if imported else "exact")
    whole = " without crop" if protocol in WHOLE_IMAGE_PROTOCOLS else ""
    own_ground_truth = OWN_PROTOCOL["ground truth"] in fmt.ground_truths  # a setting of RobotCar's
    used = {"ground truth": (ground_truth or run_ground_truth) if own_ground_truth else OWN_PROTOCOL["ground truth"],
            "pairing": pairing if RELEASE_SHIFTS.get(kind) else "exact",  # 7-Scenes: the release's is the exact one
            "test-time preprocessing": preprocess + whole}
    differs = {k: v for k, v in used.items() if v != OWN_PROTOCOL[k]}
    return ground_truth, pairing, differs


def evaluate_run(run: Path, split: str = "test", sequences: list[str] | None = None, checkpoint: str = "auto",
                 root: Path | None = None, batch_size: int = 32, workers: int = 0, progress: bool = True,
                 ground_truth: str | Seq[str] | None = None, pairing: str | None = None, protocol: str | None = None,
                 side: Executor | None = None, recall: Seq[Threshold] | None = None,
                 pseudo_gt: Path | Seq[Path] | None = None, align: str = "none") -> dict:
    """``atloc eval``: predict every frame of the split (or sequences), write metrics, CSVs and plots.

    ``checkpoint``: ``auto`` (best.pt when the run validated outside the test
    split, else last.pt), ``best``, ``last`` or a file; ``root``: the dataset
    root when the data has moved since training; ``ground_truth``: a ground
    truth of the run's dataset to score against instead of the run's (RobotCar
    ``sdk``, ``sdk-good``, ``release``; 7-Scenes ``dataset``, ``dslam``, ``sfm``),
    or several, each scored on the frames all of them list, side by side in
    ``ground_truths`` (the CSVs and plots show the first; ``atloc.ground_truths``);
    ``pseudo_gt``: the folder of each pseudo ground truth named, in order (default:
    the run's own); ``align``: ``none`` or ``similarity``, for a ground truth in
    another frame than the run's (``atloc.ground_truths``); ``pairing``:
    ``exact`` (each frame's own image) or ``release``
    (the image the release scored the frame's pose with, ``atloc.data.pairing``);
    ``protocol``: ``PROTOCOLS`` (default: the ``import.json`` protocol of a run ``atloc import``
    wrote, else ``own``), which sets the ground truth and pairing not given (and for ``geomapnet`` the whole
    image instead of the crop);
    ``side``: where the plots are drawn
    (``atloc.side_executor``; default: here, one after the other);
    ``recall``: the (metres, degrees) pairs to report the recall at (default: the dataset format's,
    ``atloc.standard_tables``).
    With ``protocol`` ``release`` or ``geomapnet`` and no ``sequences`` the split's sequences are the source's
    (``atloc.runs.release_import.protocol_sequences``).
    Returns the metrics dict written to ``<run>/metrics.json``, with
    ``protocol``, ``differs_from_own`` (setting -> value), ``split_source`` (where the sequences came from),
    ``input_size`` (the network's input, (H, W): the crop, or the whole image under ``WHOLE_IMAGE_PROTOCOLS``)
    and ``unlike_release`` / ``unlike_geomapnet`` (what that protocol cannot reproduce for this run,
    ``release_caveats``).
    """
    started = time.perf_counter()
    side = side or InlineExecutor()
    opened = open_run(run, checkpoint, root=root)  # hashes the checkpoint bytes it loads
    thresholds = recall_thresholds(opened.kind, recall)
    run_dir, cfg = opened.dir, opened.config
    if protocol is None:
        protocol = (read_import(run_dir.path) or {}).get("protocol", "own")
    names = [ground_truth] if ground_truth is None or isinstance(ground_truth, str) else list(ground_truth)
    names[0], pairing, differs = protocol_settings(protocol, opened.kind, opened.ground_truth, cfg.data.preprocess,
                                                   names[0], pairing)
    folders = [pseudo_gt] if isinstance(pseudo_gt, (str, Path)) else pseudo_gt
    split_source = "--seq" if sequences else "the scene's own split files"
    if protocol in PROTOCOL_SOURCES and not sequences:  # the source's split files, not the scene's
        sequences, split_source = protocol_sequences(run_dir.path, cfg.data, opened.kind, split, protocol)
    run_dir.ensure_writable()
    scored, left_out = open_ground_truths(opened, split, sequences, names, folders, align)
    index = scored[0].index  # every ground truth's frames, in the first's order
    images = paired_index(index, pairing)  # each frame's pose with the image it is scored on
    if pairing == "release" and not release_shifts(index.kind):
        log.info("%s: the release pairs each pose with its own image, so --pairing release is the exact one",
                 dataset_format(index.kind).title)
    # geomapnet: the whole resized image, as its eval.py (Resize(256), no crop); else the run's centre crop
    dataset = opened.dataset(images, progress=progress, whole_image=protocol in WHOLE_IMAGE_PROTOCOLS)
    device = default_device()
    if device.type == "cpu":
        reuse_freed_memory()  # each batch's activations reuse the last one's pages instead of faulting in new ones
    precision = resolve_precision(cfg.precision, device)
    model = opened.model.to(device).inference_copy()  # AtLoc: batch norm folded, weights channels-last
    normalizer = ImageNormalizer(opened.stats.image).to(device)
    timing: dict[str, float] = {}
    predict_start = time.perf_counter()
    outputs = predict(model, eval_loader(dataset, batch_size, workers), normalizer, precision, device,
                      progress=progress, desc=f"evaluating {opened.name}", timing=timing)
    predict_s = time.perf_counter() - predict_start
    predicted = FramePoses.from_outputs(outputs, index, opened.stats.pose)
    under = [score(gt, predicted, opened.stats.train_mean_m, thresholds) for gt in scored]
    poses, metrics = under[0]  # the first ground truth's, as the CSVs and plots show it
    metrics.update(model=cfg.model, checkpoint=str(opened.checkpoint_path), checkpoint_epoch=opened.epoch + 1,
                   checkpoint_digest=None, split=split, precision=precision, dataset=index.kind,
                   scene=index.scene, data_root=str(opened.data_root),
                   ground_truth=scored[0].name,
                   pairing=pairing, protocol=protocol, differs_from_own=differs, split_source=split_source,
                   input_size=list(dataset.store.image_shape) if dataset.crop_size is None else [dataset.crop_size] * 2,
                   **{f"unlike_{p}": release_caveats(cfg, index.kind, generated=bool(index.metadata), who=who)
                      if protocol == p else [] for p, who in PROTOCOL_SOURCES.items()})
    metrics.update(recall_thresholds=[list(p) for p in thresholds], recall_rule=RECALL_RULE,
                   paper_table=paper_table(metrics, index.kind, index.scene))
    metrics.update(pseudo_gt=scored[0].describe()["pseudo_gt"], frames_left_out=left_out,
                   ground_truths={gt.name: {**gt.describe(), **m} for gt, (_, m) in zip(scored, under)})
    folder_alias = {folder: alias for alias, folder in index.aliases.items()}
    for name, s in metrics["sequences"].items():
        s["alias"] = folder_alias.get(name)
        s["label"] = opened.label(name, index)
    seq_of = index.sequence_index
    id_name = dataset_format(index.kind).frame_id_name
    plots = []
    for i, seq in enumerate(index.sequences):
        m = seq_of == i
        part = FramePoses(poses.t_true[m], poses.q_true[m], poses.t_pred[m], poses.q_pred[m])
        stem = opened.stem(seq.name, index)
        write_predictions_csv(run_dir.predictions_csv(stem), part, seq.frame_ids, id_name)
        s = metrics["sequences"][seq.name]
        # which CSV these numbers describe: a kill before metrics.json leaves newer CSVs that say so
        s["predictions_file"], s["predictions_digest"] = f"{stem}.csv", file_digest(run_dir.predictions_csv(stem))
        plot = run_dir.trajectory_plot(stem)
        plots.append((plot, side.submit(plot_trajectory, plot, part.t_true, part.t_pred, index.kind,
                                        f"{cfg.model} on {s['label']}: median {s['median_t_m']:.2f} m, "
                                        f"{s['median_r_deg']:.1f}°")))
    for plot, done in plots:  # before metrics.json, which comes last: the plots it announces exist
        result_of(done, f"drawing {plot}")
    metrics["checkpoint_digest"] = opened.digest
    # where the time went (benchmarks/eval_speed.py reads it): the forward passes alone, with the loader
    # (decoding or reading the image store) around them, and the whole of this call
    metrics["seconds"] = {"forward": timing["forward"], "predict": predict_s,
                          "evaluate_run": time.perf_counter() - started}
    write_json_atomic(run_dir.metrics, metrics)
    return metrics
