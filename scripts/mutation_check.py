"""Mutation check: break the code in a scratch copy and see the tests that guard it fail.

Each entry of ``MUTATIONS`` replaces one piece of code (which must occur
exactly once, so a stale entry says so) in a copy of the repository under
``--scratch`` and runs the named tests against the copy (``PYTHONPATH`` makes
its ``atloc`` win over the installed one, in test subprocesses too). A
mutation the tests do not catch is a missing test.

    python scripts/mutation_check.py                 # all of them (about half an hour on 2 cores)
    python scripts/mutation_check.py eval-rotation-self resume-no-best
    python scripts/mutation_check.py --stale         # entries whose code was rewritten (tests/test_mutation_entries.py)
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
from pathlib import Path

SRC = Path(__file__).resolve().parents[1]
MUTATIONS = {
    # name: (file, old, new, tests)
    "eval-no-denormalise": ("atloc/pose_metrics.py", "stats.denormalize(outputs[:, :3].astype(np.float64))", "outputs[:, :3].astype(np.float64)", "tests/atloc/test_evaluate.py"),
    "eval-rotation-self": ("atloc/pose_metrics.py", "return rotation_error_deg(self.q_pred, self.q_true)", "return rotation_error_deg(self.q_pred, self.q_pred)", "tests/atloc/test_evaluate.py"),
    "eval-baseline-test-mean": ("atloc/pose_metrics.py", "np.broadcast_to(train_mean_m, poses.t_true.shape)", "np.broadcast_to(poses.t_true.mean(axis=0), poses.t_true.shape)", "tests/atloc/test_evaluate.py"),
    "resume-no-scheduler": ("atloc/train/loop.py", '            self.scheduler.load_state_dict(ck["scheduler_state_dict"])\n', "", "tests/atloc/train/test_train.py -k killed"),
    "resume-no-best": ("atloc/train/loop.py", 'self.start_epoch, self.best = ck["epoch"] + 1, ck["best_median_t_m"]', 'self.start_epoch = ck["epoch"] + 1', "tests/atloc/train/test_train.py -k survives"),
    "resume-forgets-config": ("atloc/cli/train.py", '    base = TrainConfig.load(RunDir(flags.get("out", TrainConfig().out)).config) if flags.get("resume") else None\n', "    base = None\n", "tests/atloc/train/test_train.py -k killed"),
    "seed-ignored": ("atloc/train/loop.py", "        seed = epoch_seed(cfg.seed, epoch, env.rank)", "        seed = epoch_seed(0, epoch, env.rank)", "tests/atloc/train/test_train.py -k seed"),
    "ddp-no-wrapper": ("atloc/train/loop.py", "wrapped = DistributedDataParallel(step_module) if env.enabled else step_module", "wrapped = step_module", "tests/atloc/train/test_distributed.py -k identical"),
    "ddp-no-sampler": ("atloc/train/loop.py", "self.sampler = DistributedSampler(train_set, env.world_size, env.rank, shuffle=True, seed=cfg.seed,\n                                          drop_last=True) if env.enabled else None", "self.sampler = None", "tests/atloc/train/test_distributed.py -k identical"),
    "ddp-clock-per-rank": ("atloc/train/loop.py", "        return self.env.broadcast_object(\n            cfg.max_minutes is not None and (time.perf_counter() - start_wall) / 60 >= cfg.max_minutes)", "        return (\n            cfg.max_minutes is not None and (time.perf_counter() - start_wall) / 60 >= cfg.max_minutes)", "tests/atloc/train/test_distributed.py -k decides"),
    "ddp-nan-per-rank": ("atloc/train/loop.py", "if env.any(not bool(torch.isfinite(terms.total.detach()))):", "if not bool(torch.isfinite(terms.total.detach())):", "tests/atloc/train/test_distributed.py -k non_finite"),
    "no-time-cap": ("atloc/train/loop.py", "cfg.max_minutes is not None and (time.perf_counter() - start_wall) / 60 >= cfg.max_minutes)", "False)", "tests/atloc/train/test_train.py -k zero_time_cap"),
    "cosine-off": ("atloc/train/loop.py", "    return 0.5 * (1 + math.cos(math.pi * min(1.0, progress)))", "    return 1.0", "tests/atloc/train/test_train.py -k lr_factor"),
    "store-key-no-mtime": ("atloc/data/image_store.py", "{st.st_size}|{st.st_mtime_ns}|{st.st_ctime_ns}", "{st.st_size}|{st.st_ctime_ns}", "tests/atloc/data/test_image_store.py"),
    "heads-bf16": ("atloc/models/atloc.py", "with torch.autocast(device_type=h.device.type, enabled=False):", "with contextlib.nullcontext():", "tests/atloc/test_models.py -k fp32"),
    "relative-pose-normalised": ("atloc/losses.py", "        t = t * t_std\n", "        pass\n", "tests/atloc/test_losses.py"),
    "imagenet-heads-kept": ("atloc/models/atloc.py", "[self.feature_extractor.fc, self.fc_xyz, self.fc_wpqr] if self.pretrained", "[self.feature_extractor.fc] if self.pretrained", "tests/atloc/test_models.py -k imagenet"),
    "val-on-test": ("atloc/runs/data.py", '    return "holdout" if cfg.data.val_fraction > 0 else "none"', '    return "test" if cfg.data.val_fraction > 0 else "none"', "tests/atloc/runs/test_data.py"),
    "relative-root": ("atloc/train/loop.py", "    cfg.data.dataset, cfg.data.root, cfg.data.scene = kind, root, scene\n", "    cfg.data.dataset, cfg.data.scene = kind, scene\n", "tests/atloc/runs/test_open.py -k another"),
    "best-is-full": ("atloc/train/loop.py", "save_checkpoint(run.best, inference_payload(payload))", "save_checkpoint(run.best, payload)", "tests/atloc/runs/test_checkpoint.py"),
    "ground-truth-default-good": ("atloc/data/robotcar.py", '    ground_truth: str = "sdk",\n) -> DatasetIndex:', '    ground_truth: str = "sdk-good",\n) -> DatasetIndex:', "tests/atloc/data/test_robotcar.py"),
    "ground-truth-release-true-division": ("atloc/data/robotcar_release_poses.py", "(t - lower_ts) // np.where(span == 0, 1, span)", "(t - lower_ts) / np.where(span == 0, 1, span)", "tests/atloc/data/test_robotcar_ground_truth.py"),
    "ground-truth-release-every-row": ("atloc/data/robotcar_poses.py", '"release": "good"}', '"release": "all"}', "tests/atloc/data/test_robotcar_ground_truth.py"),
    "pairing-release-no-insert": ("atloc/data/pairing.py", "np.cumsum(n + 1)[:-1]", "np.cumsum(n)[:-1]", "tests/atloc/data/test_pairing.py"),
    "undistort-xy-swapped": ("atloc/data/undistort.py", "return (lut[0].astype(np.float32), lut[1].astype(np.float32))", "return (lut[1].astype(np.float32), lut[0].astype(np.float32))", "tests/atloc/data/test_undistort.py"),
    "validate-skipped": ("atloc/train/loop.py", "        cfg.validate()\n", "", "tests/atloc/test_bad_command_lines.py -k train"),
    "demo-gamma-paper": ("atloc/demo/recipe.py", "    gamma: float = 0.0\n", "    gamma: float = -3.0\n", "tests/atloc/demo/test_recipe.py"),
    "demo-jitter-robotcar": ("atloc/demo/recipe.py", "= (0.4, 0.4, 0.3, 0.1)", "= (0.7, 0.7, 0.7, 0.5)", "tests/atloc/demo/test_recipe.py"),
    "demo-no-schedule": ("atloc/demo/recipe.py", 't.optim.schedule, t.optim.warmup_epochs = "cosine",', 't.optim.schedule, t.optim.warmup_epochs = "none",', "tests/atloc/demo/test_recipe.py"),
    "demo-weight-decay": ("atloc/demo/recipe.py", "    weight_decay: float = 0.0  #", "    weight_decay: float = 5e-4  #", "tests/atloc/demo/test_recipe.py"),
    "demo-seed-ignored": ("atloc/demo/recipe.py", 'pretrained="off", seed=cfg.seed,', 'pretrained="off", seed=0,', "tests/atloc/demo/test_recipe.py"),
    "plan-ignores-at-once": ("atloc/demo/plan.py", "    serial = 2 / at_once  # models trained", "    serial = 2.0  # models trained", "tests/atloc/demo/test_plan.py -k once"),
    "concurrent-all-threads": ("atloc/train/concurrent.py", "    return max(1, _threads(threads) // max(1, runs))", "    return _threads(threads)", "tests/atloc/train/test_concurrent.py"),
    "concurrent-child-threads-unset": ("atloc/train/concurrent.py", "    torch.set_num_threads(threads)\n    logging.basicConfig", "    logging.basicConfig", "tests/atloc/train/test_concurrent.py -k same_threads"),
    "concurrent-error-unnamed": ("atloc/train/concurrent.py", 'raise ConcurrentTrainingError(f"training {cfgs[i].out} failed: "', 'raise ConcurrentTrainingError(f"training failed: "', "tests/atloc/train/test_concurrent.py -k failing"),
    "adam-fused-weight-decay-lost": ("atloc/train/loop.py", "    return torch.optim.Adam(param_groups, lr=lr, fused=device.type in (\"cpu\", \"cuda\") or None)", "    return torch.optim.Adam([{**g, \"weight_decay\": 0.0} for g in param_groups], lr=lr, fused=device.type in (\"cpu\", \"cuda\") or None)", "tests/atloc/train/test_train.py -k fused"),
    "resnet-downsample-bias": ("atloc/models/resnet.py", "kernel_size=1, stride=stride, bias=False)", "kernel_size=1, stride=stride, bias=True)", "tests/atloc/test_resnet.py"),
    "resnet-init-fan-in": ("atloc/models/resnet.py", 'nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")', 'nn.init.kaiming_normal_(m.weight, mode="fan_in", nonlinearity="relu")', "tests/atloc/test_resnet.py -k seed"),
    "resnet-no-shortcut": ("atloc/models/resnet.py", "        out += x if self.downsample is None else self.downsample(x)\n", "        out = out + (0 if self.downsample is None else self.downsample(x))\n", "tests/atloc/test_resnet.py -k outputs"),
    "fold-skips-downsample": ("atloc/models/resnet.py", "                block.downsample = nn.Sequential(fold(conv, bn), nn.Identity())", "                pass", "tests/atloc/test_resnet.py -k folding"),
    # issue 24, the fixed cost of atloc eval: no init, mapped checkpoints, one parser, the side process, the exit
    "no-init-on-every-thread": ("atloc/models/uninitialised.py", '        if getattr(_skipping, "depth", 0):', "        if _users:", "tests/atloc/test_uninitialised.py"),
    "no-init-not-restored": ("atloc/models/uninitialised.py", "                for (module, name), original in _originals.items():\n                    setattr(module, name, original)\n", "", "tests/atloc/test_uninitialised.py"),
    "no-init-bound-names-drawn": ("atloc/models/uninitialised.py", 'BOUND_BY_NAME = ("torch.nn.modules.activation",)', "BOUND_BY_NAME = ()", "tests/atloc/test_uninitialised.py -k ms-transformer"),
    "no-init-ignored": ("atloc/models/build.py", "    with nullcontext() if init_weights else without_weight_init():", "    with nullcontext():", "tests/atloc/test_uninitialised.py"),
    "checkpoint-read-whole": ("atloc/runs/checkpoint.py", 'read_torch_file(path, "a checkpoint", mmap=not for_resume)', 'read_torch_file(path, "a checkpoint")', "tests/atloc/runs/test_checkpoint.py -k maps"),
    "cli-builds-every-parser": ("atloc/cli/__init__.py", '    commands = parser.add_subparsers(dest="command", metavar="COMMAND")\n', '    commands = parser.add_subparsers(dest="command", metavar="COMMAND")\n    [load_command(t) for t in leaves().values() if t.startswith("atloc.cli")]\n', "tests/atloc/test_cli.py"),
    "eval-digest-of-the-config": ("atloc/evaluate.py", '    metrics["checkpoint_digest"] = opened.digest', '    metrics["checkpoint_digest"] = file_digest(run_dir.config)', "tests/atloc/test_evaluate.py -k side_executor"),
    "side-plots-not-awaited": ("atloc/evaluate.py", '        result_of(done, f"drawing {plot}")', "        pass", "tests/atloc/test_side_executor.py tests/atloc/test_evaluate.py -k side_executor"),
    "poses-cache-ignores-ins": ("atloc/data/robotcar_poses.py", '    for f in (seq_dir / TIMESTAMPS_FILE, seq_dir / INS_FILE):', '    for f in (seq_dir / TIMESTAMPS_FILE,):', "tests/atloc/data/test_robotcar_poses.py -k computed_once"),
    "poses-cache-ignores-policy": ("atloc/data/robotcar_poses.py", 'f"v{POSES_VERSION}|{_SOURCE_DIGEST}|{ground_truth}|', 'f"v{POSES_VERSION}|{_SOURCE_DIGEST}|', "tests/atloc/data/test_robotcar_poses.py -k computed_once"),
    # issue 33 item 3, 7-Scenes' pseudo ground truths: the conversion, the reader's checks, the frame comparison, scoring side by side
    "pgt-rotation-not-transposed": ("atloc/data/rigid.py", "    Rt = np.swapaxes(R_wc, -1, -2)\n", "    Rt = R_wc\n", "tests/atloc/data/test_pseudo_gt.py -k by_hand"),
    "pgt-centre-not-negated": ("atloc/data/rigid.py", "    return make_pose(Rt, -np.einsum(\"...ij,...j->...i\", Rt, t_wc))", "    return make_pose(Rt, np.einsum(\"...ij,...j->...i\", Rt, t_wc))", "tests/atloc/data/test_pseudo_gt.py -k by_hand"),
    "pgt-quaternion-xyzw": ("atloc/data/pseudo_gt.py", "world_to_camera_to_pose(quat_to_matrix(v[:, 0:4]), v[:, 4:7])", "world_to_camera_to_pose(quat_to_matrix(v[:, [1, 2, 3, 0]]), v[:, 4:7])", "tests/atloc/data/test_pseudo_gt.py -k by_hand"),
    "pgt-unit-quaternion-unchecked": ("atloc/data/pseudo_gt.py", "        if abs(norm - 1.0) > QUATERNION_ATOL:", "        if False:", "tests/atloc/data/test_pseudo_gt.py -k bad_line"),
    "pgt-frame-not-in-scene-accepted": ("atloc/data/pseudo_gt.py", "        if name == seq.name and frame not in have:", "        if False:", "tests/atloc/data/test_pseudo_gt.py -k bad_line"),
    "pgt-drops-uncounted": ("atloc/data/pseudo_gt.py", "poses=pgt.poses[found[keep]], dropped=seq.dropped + dropped)", "poses=pgt.poses[found[keep]], dropped=seq.dropped)", "tests/atloc/data/test_pseudo_gt.py -k dropped"),
    "same-frame-ignores-scale": ("atloc/data/pseudo_gt.py", "return (abs(self.scale - 1.0) <= SAME_FRAME[\"scale\"] and ", "return (", "tests/atloc/data/test_pseudo_gt.py -k each_part"),
    "frame-check-skipped": ("atloc/ground_truths.py", "        if not gt.fit.same_frame and align == \"none\":", "        if False:", "tests/atloc/test_ground_truths.py -k refused"),
    "align-not-applied": ("atloc/ground_truths.py", "        gt.aligned = align == \"similarity\"", "        gt.aligned = False", "tests/atloc/test_ground_truths.py -k side_by_side"),
    "baseline-not-aligned": ("atloc/ground_truths.py", "        return self.fit.positions(train_mean_m[None])[0] if self.aligned else train_mean_m", "        return train_mean_m", "tests/atloc/test_ground_truths.py -k side_by_side"),
    "pseudo-gt-folders-reversed": ("atloc/ground_truths.py", "    given = iter(folders)", "    given = iter(folders[::-1])", "tests/atloc/test_ground_truths.py -k side_by_side"),
    "ground-truths-not-common-frames": ("atloc/ground_truths.py", "    cut, left_out = common_frames([gt.index for gt in scored])", "    cut, left_out = [gt.index for gt in scored], 0", "tests/atloc/test_ground_truths.py -k left_out"),
    "old-sdk-kept-for-7scenes": ("atloc/runs/config.py", "        if cfg.schema < 4 and cfg.data.ground_truth == \"sdk\":", "        if False:", "tests/atloc/test_ground_truths.py -k older"),
    "poses-cache-keeps-errors": ("atloc/data/robotcar_poses.py", "    except OSError:  # a missing file: computing says which, in its own words\n        cached = None", "    except OSError:  # a missing file: computing says which, in its own words\n        return np.zeros(0, np.int64), np.zeros((0, 4, 4)), 0", "tests/atloc/data/test_robotcar.py"),
    "exit-collects": ("atloc/command.py", "    gc.freeze()\n    sys.exit(code)", "    sys.exit(code)", "tests/atloc/test_command.py -k exit"),
    "plan-cuts-slow": ("atloc/demo/plan.py", "                epochs = needed\n", "", "tests/atloc/demo/test_plan.py"),
    "saliency-no-times-input": ("explain/saliency_methods.py", "        return grad * x\n", "        return grad\n", "tests/explain/test_saliency.py -k exact"),
    "saliency-channel-sum": ("explain/saliency_methods.py", "        return min_max_maps(attr.abs().amax(dim=1))\n", "        return min_max_maps(attr.abs().sum(dim=1))\n", "tests/explain/test_saliency.py -k exact"),
    "overlay-bgr": ("explain/render.py", "return (colormaps[colormap](np.clip(maps, 0, 1))[..., :3] * 255)", "return (colormaps[colormap](np.clip(maps, 0, 1))[..., 2::-1] * 255)", "tests/explain/test_render.py -k render"),
    "video-no-bgr": ("explain/render.py", "writer.write(cv2.cvtColor(frame, cv2.COLOR_RGB2BGR))", "writer.write(frame)", "tests/explain/test_render.py -k video"),
    # (the digest and the target are in a cache file's path and in its key: removing either alone changes nothing)
    "saliency-path-no-target": ("explain/saliency.py", 'path = sequence_dir(ref) / f"saliency_{chosen.name}_{target}.npz"', 'path = sequence_dir(ref) / f"saliency_{chosen.name}.npz"', "tests/explain/test_saliency.py -k cached"),
    # issue 22: Grad-CAM's layer rule, SmoothGrad's seed, both in the key; the one rendering
    "gradcam-layer4": ("explain/saliency_methods.py", "        cam = ca.LayerGradCam(forward, model.spatial_layers()[layer.name])", '        cam = ca.LayerGradCam(forward, model.spatial_layers()["layer4"])', "tests/explain/test_saliency.py -k gradcam_is_exact"),
    "smoothgrad-unseeded": ("explain/method_options.py", "        torch.manual_seed(seed)\n", "        pass\n", "tests/explain/test_saliency.py -k seeded_frame_by_frame"),
    "gradcam-layer-not-in-key": ("explain/saliency_methods.py", '        return {"layer": self.layer(source, crop).name}', "        return {}", "tests/explain/test_saliency.py -k gradcams_layer_is_in_the_cache_key"),
    "smoothgrad-seed-not-in-key": ("explain/saliency_methods.py", "        return vars(replace(options, internal_batch_size=None))\n", '        return {k: v for k, v in vars(replace(options, internal_batch_size=None)).items() if k != "seed"}\n', "tests/explain/test_saliency.py -k seed_is_in_the_cache_key"),
    # issue 23: the release's saliency map (explain/saliency.py, method "release")
    "release-sum-not-mean": ("explain/saliency_targets.py", "RELEASE_TARGET: lambda: outputs.mean(dim=1)", "RELEASE_TARGET: lambda: outputs.sum(dim=1)", "tests/explain/test_saliency_release.py -k raw_map"),
    "release-translation-only": ("explain/saliency_targets.py", "RELEASE_TARGET: lambda: outputs.mean(dim=1)", "RELEASE_TARGET: lambda: t.mean(dim=1)", "tests/explain/test_saliency_release.py -k hand_written"),
    "release-divided-by-max": ("explain/saliency_methods.py", "        return min_max_maps(attr.abs().amax(dim=1))\n", "        return normalise_maps(attr.abs().amax(dim=1))\n", "tests/explain/test_saliency_release.py -k unit_range"),
    "release-target-ignored": ("explain/saliency_methods.py", "        if target not in (None, RELEASE_TARGET):\n", "        if False:\n", "tests/explain/test_saliency_release.py -k refuses"),
    "render-ignores-value": ("explain/render.py", "    weight = (display.alpha * values)[..., None]", "    weight = np.full_like(values, display.alpha)[..., None]", "tests/explain/test_render.py -k render"),
    "render-not-upsampled-smoothly": ("explain/render.py", "cv2.INTER_NEAREST if display.raw else cv2.INTER_CUBIC", "cv2.INTER_NEAREST", "tests/explain/test_render.py -k upsamples_smoothly"),
    "rerun-saliency-not-rendered": ("views/trajectory.py", "        return saliency_panels(images(kept), maps, Display(), with_image=False), mask", "        return np.repeat((maps[..., None] * 255).astype(np.uint8), 3, axis=-1), mask", "tests/views/test_trajectory.py -k predictions_csv"),
    # issue 13: the attention's init, the training diagnostics, robustness bins, retrieval, curves
    "identity-init-ignored": ("atloc/models/atloc.py", "            self.att.zero_output()\n", "            pass\n", "tests/atloc/test_attention_init.py"),
    "identity-keeps-weight": ("atloc/models/attention.py", "        nn.init.zeros_(self.W.weight)\n", "", "tests/atloc/test_attention_init.py -k exactly"),
    "open-run-forgets-init": ("atloc/runs/open.py", "dropout=cfg.dropout, attention_init=cfg.attention_init,\n", "dropout=cfg.dropout,\n", "tests/atloc/train/test_attention_diagnostics.py -k resumed"),
    "diagnostics-wrong-branch": ("atloc/evaluate.py", "attention_statistics(f.attention, f.encoder, f.attended).items()", "attention_statistics(f.attention, f.attended, f.attended).items()", "tests/atloc/train/test_attention_diagnostics.py"),
    "diagnostics-start-every-epoch": ("atloc/train/loop.py", 'row["attention_start"], self.attention_start = self.attention_start, None', 'row["attention_start"] = self.attention_start', "tests/atloc/train/test_attention_diagnostics.py -k validation_rows"),
    "robustness-right-closed": ("explain/robustness.py", "which = np.digitize(values, edges) - 1", "which = np.digitize(values, edges, right=True) - 1", "tests/explain/test_robustness.py -k toy"),
    "speed-per-frame": ("explain/robustness.py", "        step = np.divide(step, dt, out=np.full_like(step, np.nan), where=dt > 0)\n", "", "tests/explain/test_robustness.py -k speed"),
    "knn-first-only": ("explain/retrieval.py", "t = np.asarray(t_reference, np.float64)[index].mean(axis=1)", "t = np.asarray(t_reference, np.float64)[index][:, 0]", "tests/explain/test_retrieval.py -k knn_pose"),
    "nn1-against-prediction": ("explain/retrieval.py", '"nn1_t_m": np.linalg.norm(f.t_true - train.t_true[nn1], axis=1)', '"nn1_t_m": np.linalg.norm(f.t_pred - train.t_true[nn1], axis=1)', "tests/explain/test_retrieval.py -k frame_table"),
    "curves-no-start": ("explain/curves.py", '        if "attention_start" in r:', '        if False:', "tests/explain/test_curves.py"),
    "train-no-lock": ("atloc/train/loop.py", "held.enter_context(run_lock(run.path)), ", "", "tests/faults/test_run_lock.py -k second_trainer"),
    "lock-not-exclusive": ("atloc/runs/lock.py", "fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)", "fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)", "tests/faults/test_run_lock.py -k exclusive"),
    "resume-forgets-last-row": ("atloc/runs/run_dir.py", "            kept.append(last_row)\n", "            pass\n", "tests/faults/test_kill_resume.py -k whole"),
    "resume-keeps-extra-rows": ("atloc/runs/run_dir.py", 'kept = [r for r in self._metrics_rows(current) if r.get("epoch", 0) <= epoch]', "kept = self._metrics_rows(current)", "tests/faults/test_kill_resume.py -k whole"),
    "checkpoint-write-uncaught": ("atloc/runs/checkpoint.py", "    except (OSError, RuntimeError) as exc:  # torch's", "    except ZeroDivisionError as exc:  # torch's", "tests/faults/test_full_disk.py"),
    "features-no-attention-stats": ("explain/cache.py", "            stats = attention_statistics(f.attention, f.encoder, f.attended)", "            stats = attention_statistics(f.attention, f.encoder, f.encoder)", "tests/explain/test_cache.py -k forward_pass"),
    "share-whole-map": ("explain/distractor_stats.py", "    on = (maps * masks).sum(axis=(1, 2))", "    on = maps.sum(axis=(1, 2)) * masks.mean(axis=(1, 2))", "tests/explain/test_distractors_and_attention.py -k share"),
    "crop-masks-uncropped": ("explain/annotations.py", "        out[i] = m[top:top + crop, left:left + crop]", "        out[i] = cv2.resize(m, (crop, crop), interpolation=cv2.INTER_AREA)", "tests/explain/test_distractors_and_attention.py -k crop_masks"),
    "annotations-misaligned": ("explain/annotations.py", "    rows = np.array([row_of[int(f)] for f in frame_ids])", "    rows = np.arange(len(frame_ids))[::-1]", "tests/explain/test_distractors_and_attention.py -k crop_masks"),
    # issue 22: the distractor share's location-matched nulls, the block bootstrap, robustness on the crop
    "null-permutation-own-mask": ("explain/distractor_stats.py", "under_others = np.where(other_area > 0, (far * c).sum(axis=1) / other_area, np.nan)", "under_others = np.where(area > 0, np.diag(c) / area, np.nan)", "tests/explain/test_distractor_nulls.py -k definitions"),
    # issue 30: intervals that cover (explain/intervals.py, the nulls recomputed without each group)
    "jackknife-fixed-groups": ("explain/intervals.py", "        groups = int(np.clip(effective // FRAMES_PER_GROUP, MIN_GROUPS, MAX_GROUPS))", "        groups = 8", "tests/explain/test_intervals.py -k more_correlated"),
    "jackknife-nulls-held": ("explain/distractor_stats.py", "                permutation, mean_map = location_nulls(cross[np.ix_(rows, rows)], area[rows], gap, frames=rows)", "                permutation, mean_map = (v[rows] for v in location_nulls(cross, area, gap))", "tests/explain/test_distractor_nulls.py -k recomputes"),
    "subset-gap-by-position": ("explain/distractor_stats.py", "    far = far_frames(np.arange(len(area)) if frames is None else frames, gap)", "    far = far_frames(np.arange(len(area)), gap)", "tests/explain/test_distractor_nulls.py -k subset"),
    "crop-masks-linear": ("atloc/data/image_store.py", "    interp = cv2.INTER_AREA if height < h else cv2.INTER_LINEAR", "    interp = cv2.INTER_LINEAR", "tests/explain/test_distractor_nulls.py -k demo_resize"),
    "robustness-render-fraction": ("explain/robustness.py", '    out = {"distractor_fraction": masks.astype(np.float64).mean(axis=(1, 2))}', '    out = {"distractor_fraction": notes.values["distractor_fraction"].astype(np.float64)}', "tests/explain/test_robustness.py -k crops"),
    # the viewers
    "north-east-not-swapped": ("atloc/data/robotcar.py", "NEA_TO_ENU = ((0.0, 1.0, 0.0), (1.0, 0.0, 0.0), (0.0, 0.0, 1.0))", "NEA_TO_ENU = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))", "tests/views/test_frames.py tests/views/test_rerun_view.py -k paths_and_series"),
    "north-east-swap-in-trajectory": ("views/frames.py", "    return _check(t, (3,), \"t\") @ np.asarray(display_frame(kind).position).T", "    return _check(t, (3,), \"t\")", "tests/views/test_trajectory.py -k direction_of_travel"),
    "no-body-to-optical": ("views/frames.py", "    return np.asarray(d.rotation) @ _check(R, (3, 3), \"R\") @ np.asarray(d.camera)", "    return np.asarray(d.rotation) @ _check(R, (3, 3), \"R\")", "tests/views/test_rerun_view.py -k point_ahead"),
    "ned-not-converted": ("views/frames.py", "    return np.asarray(d.rotation) @ _check(R, (3, 3), \"R\") @ np.asarray(d.camera)", "    return _check(R, (3, 3), \"R\") @ np.asarray(d.camera)", "tests/views/test_frames.py -k facing_north"),
    "truth-strip-is-prediction": ("views/rerun_view.py", "    rec.log(\"world/truth\", rr.LineStrips3D([truth_t]", "    rec.log(\"world/truth\", rr.LineStrips3D([view.prediction[:, :3, 3].astype(np.float32) if view.has_prediction else truth_t]", "tests/views/test_rerun_view.py -k paths_and_series"),
    "camera-mat-transposed": ("views/rerun_view.py", "translation=truth_t, mat3x3=view.truth[:, :3, :3].astype(np.float32)))", "translation=truth_t, mat3x3=view.truth[:, :3, :3].transpose(0, 2, 1).astype(np.float32)))", "tests/views/test_rerun_view.py -k point_ahead"),
    "pinhole-native-intrinsics": ("views/trajectory.py", "    view.intrinsics = fr.crop_intrinsics(native, shape, data.crop_size, data.preprocess)\n", "", "tests/views/test_rerun_view.py -k point_ahead"),
    "crop-offset-forgotten": ("views/frames.py", "    return Intrinsics(scaled.fx, scaled.fy, scaled.cx - left, scaled.cy - top, crop, crop)", "    return Intrinsics(scaled.fx, scaled.fy, scaled.cx, scaled.cy, crop, crop)", "tests/views/test_frames.py -k crop"),
    "errors-series-swapped": ("views/rerun_view.py", "(\"position_m\", view.t_error_m, ", "(\"position_m\", view.r_error_deg, ", "tests/views/test_rerun_view.py -k paths_and_series"),
    "colour-ignores-error": ("views/error_scale.py", "        x = np.clip(np.nan_to_num(np.asarray(errors, np.float64), nan=self.vmax) / self.vmax, 0.0, 1.0)\n        return (colormaps", "        x = np.zeros(len(errors))\n        return (colormaps", "tests/views/test_error_scale.py"),
    "image-every-ignored": ("views/rerun_view.py", "        every = image_every or default_image_every(n)", "        every = default_image_every(n)", "tests/views/test_rerun_view.py -k every_kth"),
    "saliency-rows-misaligned": ("views/trajectory.py", "        maps = held[\"maps\"][[where[int(r)] for r in kept]].astype(np.float32)", "        maps = held[\"maps\"][:len(kept)].astype(np.float32)\n        mask = np.ones(len(rows), bool)", "tests/views/test_trajectory.py -k predictions_csv"),
    "stale-csv-accepted": ("views/trajectory.py", "    if len(ids) != len(index_frame_ids) or not np.array_equal(ids, index_frame_ids):", "    if False:", "tests/views/test_trajectory.py -k stale"),
    "no-eval-hint": ("views/trajectory.py", "                         f\"run `{hint}` first\")", "                         f\"run it first\")", "tests/views/test_trajectory.py -k without_predictions"),
    "viser-binds-all": ("views/viser_view.py", "    server = viser.ViserServer(host=host, port=port, verbose=False)", "    server = viser.ViserServer(host=\"0.0.0.0\", port=port, verbose=False)", "tests/views/test_viser_view.py -k 127"),
    "viser-no-port-check": ("views/viser_view.py", "    if port != 0:\n        check_port(host, port, \"--port\")\n    server = viser.ViserServer(host=host, port=port, verbose=False)\n    if port != 0 and server.get_port() != port:", "    server = viser.ViserServer(host=host, port=port, verbose=False)\n    if False:", "tests/views/test_viser_view.py -k port_in_use"),
    "viser-slider-dead": ("views/viser_scene.py", "        self.slider.on_update(user(lambda: self.set_frame(int(self.slider.value))))", "        pass", "tests/views/test_viser_view.py -k slider"),
    "viser-camera-not-moved": ("views/viser_scene.py", "            cur[\"truth\"].position, cur[\"truth\"].wxyz = T[:3, 3], fr.rotation_wxyz(T)", "            cur[\"truth\"].position = T[:3, 3]", "tests/views/test_viser_view.py -k slider"),
    "viser-never-stops": ("views/viser_scene.py", "    def stop(self) -> None:\n        self.server.stop()", "    def stop(self) -> None:\n        pass", "tests/views/test_viser_view.py -k frees_the_port"),
    "viser-compare-is-self": ("views/viser_scene.py", "                other = self.load(source, view.name)", "                other = view", "tests/views/test_viser_view.py -k second_run"),
    "up-sign-flipped": ("views/frames.py", "    mean_up = -poses[:, :3, 1].mean(axis=0)", "    mean_up = poses[:, :3, 1].mean(axis=0)", "tests/views/test_frames.py -k up_is"),
    "serve-port-unchecked": ("views/rerun_view.py", "        check_port(host, port, \"--port\")\n", "", "tests/views/test_rerun_view.py -k bad_input"),
    "cli-imports-views-eagerly": ("atloc/cli/__init__.py", "from atloc import __version__\n", "from atloc import __version__\nimport views.rerun_view  # noqa\n", "tests/views/test_cli.py -k inside_cli"),
    "demo-no-views": ("atloc/cli/demo.py", "    built.update(build_demo_views(out, progress))\n", "", "tests/atloc/demo/test_demo.py"),
    # the app
    "app-run-escape": ("app/runs.py", "    if path != base and base not in path.parents:", "    if False:", "tests/app/test_app.py -k inside"),
    "app-broken-run-crashes": ("app/runs.py", "    except AtLocError as exc:\n        return OpenedRun(name, None, str(exc))", "    except ZeroDivisionError as exc:\n        return OpenedRun(name, None, str(exc))", "tests/app/test_app.py -k broken"),
    "app-viser-public": ("app/trajectories.py", 'host="127.0.0.1", port=0', 'host="0.0.0.0", port=0', "tests/app/test_app.py -k trajectories"),
    # issue 15: bad input, caches under kills and two writers
    "config-no-type-check": ("atloc/runs/config.py", '        if problem:\n            raise ValueError(f"{name} {value!r}: {problem}")\n', "", "tests/faults/test_bad_inputs.py -k wrong_type"),
    "config-newer-schema-read": ("atloc/runs/config.py", "d[\"schema\"] > SCHEMA:", "d[\"schema\"] > 10 ** 6:", "tests/faults/test_bad_inputs.py -k newer"),
    "cli-oserror-traceback": ("atloc/command.py", "    except OSError as exc:  # a path the user gave", "    except ZeroDivisionError as exc:  # a path the user gave", "tests/faults/test_bad_inputs.py -k folder_is_a_file"),
    "explain-cli-argparse-usage": ("atloc/command.py", "        args = parser.parse_args(argv)\n    except UsageError as exc:\n        print(exc, file=sys.stderr)\n        return 2\n", "        args = parser.parse_args(argv)\n    except ZeroDivisionError:\n        pass\n", "tests/faults/test_bad_inputs.py -k not_an_integer"),
    "annotations-pickle-message": ("atloc/data/synth/annotations.py", "    if not zipfile.is_zipfile(path):", "    if False:", "tests/faults/test_bad_inputs.py -k annotations"),
    "checkpoint-protocol-warning": ("atloc/models/torch_file.py", '            warnings.filterwarnings("ignore", message="Detected pickle protocol")\n', "", "tests/faults/test_bad_inputs.py -k plain_pickle"),
    "eval-clears-metrics-first": ("atloc/evaluate.py", "    run_dir.ensure_writable()\n", "    run_dir.ensure_writable()\n    run_dir.metrics.unlink(missing_ok=True)\n", "tests/faults/test_bad_inputs.py -k image_truncated"),
    "app-metrics-crash": ("app/pages.py", "        except AtLocError as exc:  # one damaged run: its line, the others' numbers", "        except ZeroDivisionError as exc:", "tests/app/test_app.py -k damaged"),
    "atomic-shared-temp": ("atloc/fileio.py", 'tmp = path.with_name(f".{path.stem}.{_HOST}-{os.getpid()}.tmp{path.suffix}")', 'tmp = path.with_name(f".{path.stem}.tmp{path.suffix}")', "tests/faults/test_cache_writers.py tests/atloc/test_fileio.py"),
    "atomic-no-sweep": ("atloc/fileio.py", "    remove_dead_temporaries(path)\n    tmp =", "    tmp =", "tests/faults/test_cache_writers.py -k killed"),
    "sweep-live-writers": ("atloc/fileio.py", "(host or _HOST) != _HOST or _process_alive(int(pid))", "(host or _HOST) != _HOST", "tests/atloc/test_fileio.py"),
    "store-meta-not-restored": ("atloc/data/image_store.py", "                    if not store.meta:", "                    if False:", "tests/atloc/data/test_image_store.py -k description"),
    "robustness-out-in-cwd": ("explain/robustness.py", 'out = Path(out) if out is not None else opened[0].dir.path / "explain" / "robustness"', 'out = Path(out) if out is not None else Path("robustness")', "tests/faults/test_outputs_stay_in_the_run.py"),
    "saliency-writes-into-data": ("explain/saliency.py", 'opened.dir.path / "explain" / "saliency" / ref.stem / f"{name}_{target}"', 'opened.data_root / "saliency" / ref.stem / f"{name}_{target}"', "tests/faults/test_outputs_stay_in_the_run.py"),
    "streamlit-config-public": (".streamlit/config.toml", 'address = "127.0.0.1"', 'address = "0.0.0.0"', "tests/faults/test_servers.py -k readme"),
    "rerun-serve-public": ("views/rerun_view.py", 'cmd = [rerun_command(), "--serve-web", "--bind", host,', 'cmd = [rerun_command(), "--serve-web", "--bind", "0.0.0.0",', "tests/faults/test_servers.py -k rerun"),
    "checkpoint-unsafe-load": ("atloc/models/torch_file.py", 'return torch.load(path, map_location="cpu", weights_only=True, mmap=', 'return torch.load(path, map_location="cpu", weights_only=False, mmap=', "tests/faults/test_checkpoint_safety.py"),
    "resume-remeasures-precision": ("atloc/train/loop.py", '    if cfg.precision == "auto" and recorded in ("bf16", "fp32"):', '    if False:', "tests/atloc/train/test_train.py -k keeps_the_precision"),
    "serve-stops-wrapper-only": ("atloc/servers.py", "    proc = subprocess.Popen(cmd, start_new_session=True)\n", "    proc = subprocess.Popen(cmd)\n", "tests/faults/test_servers.py -k rerun"),
    "precision-per-rank": ("atloc/train/loop.py", "    return env.broadcast_object(env.on_main(resolve_precision, cfg.precision, device))", "    return resolve_precision(cfg.precision, device)", "tests/atloc/train/test_distributed.py -k precision"),
    "eval-digest-ignored": ("atloc/runs/run_dir.py", "(not path.is_file() or file_digest(path) != digest)", "not path.is_file()", "tests/faults/test_eval_interrupted.py"),
    "call-main-drops-unknown": ("atloc/command.py", "    if unknown and not any(", "    if False and not any(", "tests/atloc/test_command.py -k refuses"),
    "call-main-positional": ("atloc/command.py", "    return main(**given)\n", "    return main(*given.values())\n", "tests/atloc/test_command.py -k whatever_the_order"),
    "synth-size-odd-allowed": ("atloc/data/synth/writers.py", "height < 16 or width % 2 or height % 2:", "height < 16:", "tests/atloc/data/test_synth.py -k refuse"),
    "synth-few-frames-allowed": ("atloc/data/synth/writers.py", "    if frames < 5:", "    if frames < 4:", "tests/atloc/data/test_synth.py -k refuse"),
    "deferred-cycle-allowed": ("tests/test_deferred_imports.py", '            problems.append(f"{key}: {reason}: break the cycle (what both need, in a module below both)")\n', "", "tests/test_deferred_imports.py -k scan_sees"),
    "faithfulness-all-nan-warns": ("explain/faithfulness_metrics.py", "float(nan_mean(aucs[q][i, c, o]))", "float(np.nanmean(aucs[q][i, c, o]))", "tests/explain/test_faithfulness.py -k beats_random"),
    "call-main-refuses-var-keyword": ("atloc/command.py", " and not any(p.kind is p.VAR_KEYWORD for p in params.values()):", ":", "tests/atloc/test_command.py -k any_keyword"),
    "explain-own-flags": ("atloc/cli/__init__.py", 'command_for(words).cli(rest, prog=prog)', 'command_for(words).cli(rest[1:], prog=prog)', "tests/atloc/test_command.py -k calls_main"),
    "explain-prog-python-m": ("atloc/cli/__init__.py", '    prog = "atloc " + " ".join(ours[len(ours) - len(words):])\n', '    prog = "python -m explain." + words[-1]\n', "tests/atloc/test_command.py -k one_line_with_its_own_name"),
    "layers-skip-lazy": ("tests/test_layers.py", "        self.functions += 1\n        for stmt in node.body:\n            self.visit(stmt)\n", "        self.functions += 1\n", "tests/test_layers.py -k lazy"),
    "explain-imports-views": ("explain/feature_distance.py", "def distances_to(features: np.ndarray, start: int) -> np.ndarray:\n", "def distances_to(features: np.ndarray, start: int) -> np.ndarray:\n    from views import frames  # noqa\n", "tests/test_layers.py -k upward"),
    "sequence-names-no-aliases": ("atloc/data/readers.py", "    return [a for f in folders if (a := alias_of(f, aliases))] + folders\n", "    return folders\n", "tests/explain/test_cache.py -k unknown"),
    "store-in-place": ("atloc/data/image_store.py", "    with atomic_path(path) as tmp:\n        out = np.lib.format.open_memmap(tmp,", "    with contextlib.nullcontext(path) as tmp:\n        out = np.lib.format.open_memmap(tmp,", "tests/faults/test_cache_writers.py -k store_build"),
    # issue 22: a cache key that cannot go stale (explain/cache_key.py; the image store's file identity)
    "store-key-no-ctime-ino": ("atloc/data/image_store.py", "|{st.st_mtime_ns}|{st.st_ctime_ns}|{st.st_ino}\\n", "|{st.st_mtime_ns}\\n", "tests/atloc/data/test_image_store.py -k in_place"),
    "cache-key-no-frames": ("explain/cache_key.py", " images=frames_identity(ref),", "", "tests/explain/test_cache_key.py -k rewritten_in_place"),
    "cache-key-no-annotations": ("explain/cache_key.py", " annotations=annotations_digest(ref),", "", "tests/explain/test_cache_key.py -k annotations"),
    "cache-code-constant": ("explain/cache_key.py", "    h = hashlib.sha256(source_digest(source_files(kind)).encode())\n", '    h = hashlib.sha256(b"1")\n', "tests/explain/test_cache_key.py -k code_version_changes"),
    "release-crop-floor": ("atloc/data/release.py", "    return python2_round((height - size) / 2.0), python2_round((width - size) / 2.0)", "    return (height - size) // 2, (width - size) // 2", "tests/atloc/runs/test_release_import.py -k equals_the_release"),
    "release-resize-opencv": ("atloc/data/release.py", "    return np.asarray(Image.fromarray(np.ascontiguousarray(image)).resize((nw, nh), Image.BILINEAR))", "    import cv2\n    return cv2.resize(image, (nw, nh), interpolation=cv2.INTER_AREA)", "tests/atloc/runs/test_release_import.py -k equals_the_release"),
    "release-std-is-variance": ("atloc/data/release.py", "        return tuple(math.sqrt(v) for v in self.image_variance)", "        return tuple(self.image_variance)", "tests/atloc/runs/test_release_import.py -k equals_the_release"),
    "import-ignores-preprocess": ("atloc/runs/data.py", "                       preprocess=data.preprocess)", "                       )", "tests/atloc/runs/test_release_import.py -k equals_the_release"),
    "protocol-default-own": ("atloc/evaluate.py", '        protocol = (read_import(run_dir.path) or {}).get("protocol", "own")', '        protocol = "own"', "tests/atloc/runs/test_release_import.py -k robotcar_run"),
    # issue 30: faithfulness in pose units (explain/faithfulness.py)
    "faithfulness-least-salient-first": ("explain/deletion_orders.py", 'return np.argsort(-np.asarray(scores, np.float64), axis=1, kind="stable")', 'return np.argsort(np.asarray(scores, np.float64), axis=1, kind="stable")', "tests/explain/test_faithfulness.py -k region_first"),
    "faithfulness-insertion-deletes": ("explain/deletion_orders.py", '    removed = first if curve == "deletion" else ~first\n', "    removed = first\n", "tests/explain/test_faithfulness.py -k replace_exactly"),
    "faithfulness-road-uniform-weights": ("explain/imputation.py", "        diagonal[i] += weight\n", "        diagonal[i] += 1 / 8\n", "tests/explain/test_faithfulness.py tests/explain/test_quantus_peer.py -k road"),
    # issue 30: sanity checks, controls beside every distractor claim
    "randomise-params-only": ("explain/randomise.py", "    return [k for k in model.state_dict() if k.startswith(wanted)]", "    return [k for k, _ in model.named_parameters() if k.startswith(wanted)]", "tests/explain/test_randomise.py"),
    "randomise-cascade-is-one-stage": ("explain/randomise.py", "        return names[:self.depth] if self.mode == \"cascade\" else [names[self.depth - 1]]", "        return [names[self.depth - 1]]", "tests/explain/test_randomise.py"),
    "sanity-ignores-the-input": ("explain/sanity_verdict.py", "    if d.lo > 0:\n        reasons.append(f\"the map is closer to the input alone", "    if False:\n        reasons.append(f\"the map is closer to the input alone", "tests/explain/test_sanity.py -k closer_to_the_input"),
    "sanity-key-without-seed": ("explain/controls.py", "where = None if randomisation is None else {**asdict(randomisation),", "where = None if randomisation is None else {\"mode\": randomisation.mode, \"depth\": randomisation.depth,", "tests/explain/test_sanity.py -k cached"),
    "distractors-controls-ignored": ("explain/distractor_tables.py", "summary.at[at[0], \"verdict\"] = NOT_SPECIFIC if reasons else said", "summary.at[at[0], \"verdict\"] = said", "tests/explain/test_distractor_nulls.py -k claim"),
    "permute-poses-ignored": ("atloc/runs/data.py", "    if train and data.permute_poses is not None:", "    if False:", "tests/atloc/train/test_train.py -k permuted"),
    "smoothgrad-abs-of-mean": ("explain/saliency_methods.py", "stdevs=options.smoothgrad_stdev, abs=True,", "stdevs=options.smoothgrad_stdev, abs=False,", "tests/explain/test_saliency.py -k absolute_gradient_of_each"),
    # issue 30, cost: the sanity check's features made once, faithfulness's images made once
    "features-signed-are-absolute": ("explain/similarity.py", "        out[\"spearman_signed\"] = rows_pearson(a.signed_ranks, b.signed_ranks)", "        out[\"spearman_signed\"] = rows_pearson(a.ranks, b.ranks)", "tests/explain/test_similarity.py"),
    # issue 31: a cached result is keyed by the checkpoint bytes loaded, the statistics and the libraries
    "digest-after-the-load": ("atloc/runs/open.py", "            return Run(run_dir, cfg, stats, model, ck_path, epoch, cfg.data.root, digest)", "            return Run(run_dir, cfg, stats, model, ck_path, epoch, cfg.data.root)", "tests/explain/test_cache_key.py -k filed_under"),
    "open-trusts-a-rewritten-file": ("atloc/runs/open.py", "        if file_identity(ck_path) == before:", "        if True:", "tests/explain/test_cache_key.py -k rewritten_while"),
    "digest-of-a-file-being-written": ("atloc/fileio.py", "    if file_identity(path) != identity:\n        raise FileChanged", "    if False:\n        raise FileChanged", "tests/explain/test_cache_key.py -k written_while"),
    "key-without-stats": ("explain/cache_key.py", "digest=ref.run.digest, stats=ref.run.stats.to_dict(), sequence=ref.name,", "digest=ref.run.digest, sequence=ref.name,", "tests/explain/test_cache_key.py -k field"),
    "code-without-libraries": ("explain/cache_key.py", "    h.update(json.dumps(library_versions(), sort_keys=True).encode())", "    pass", "tests/explain/test_cache_key.py -k libraries"),
    "ig-completeness-gap-reversed": ("explain/saliency_methods.py", "    gap = (target_values(model(x.float()), target, truth) -\n           target_values(model(torch.zeros_like(x, dtype=torch.float32)), target, truth)).double()", "    gap = (target_values(model(torch.zeros_like(x, dtype=torch.float32)), target, truth) -\n           target_values(model(x.float()), target, truth)).double()", "tests/explain/test_saliency.py -k completeness"),
    "colour-bar-full-opacity": ("explain/render.py", "    return render_saliency(grey, values[None], plain)[0, 0] if not display.raw else heatmap(values, display.colormap)[0]", "    return heatmap(values, display.colormap)[0]", "tests/explain/test_render.py -k colour_bar"),
    "sequence-scale-stretched-per-frame": ("explain/render.py", '    if display.scale == "frame":  # a sequence', "    if True:  # a sequence", "tests/explain/test_render.py -k one_scale"),
    "raw-maps-not-rescaled": ("explain/saliency_methods.py", "        return (maps * raw_max[:, None, None]).astype(np.float32)", "        return maps", "tests/explain/test_saliency.py -k own_units"),
    "identity-without-ctime": ("atloc/fileio.py", "    return st.st_size, st.st_mtime_ns, st.st_ctime_ns, st.st_ino, st.st_dev", "    return st.st_size, st.st_mtime_ns, st.st_ino, st.st_dev", "tests/explain/test_cache_key.py -k annotations_key"),
    "distance-correlation-pearson": ("explain/embedding_metrics.py", "    return float(spearmanr(d_feature, d_position).statistic), len(d_feature)", "    return float(np.corrcoef(d_feature, d_position)[0, 1]), len(d_feature)", "tests/explain/test_embedding_metrics.py -k spearman"),
    "ig-steps-halved": ("explain/saliency_methods.py", "baselines=torch.zeros_like(frames), n_steps=options.ig_steps,", "baselines=torch.zeros_like(frames), n_steps=max(1, options.ig_steps // 2),", "tests/explain/test_saliency.py -k takes_its_steps"),
    "gradxinput-without-input": ("explain/saliency_methods.py", "        return grad * x\n", "        return grad * x.detach().abs().clamp_max(1)\n", "tests/explain/test_saliency.py -k real_model"),
    "computed-by-attention-empty": ("explain/cache_key.py", '    "attention": FORWARD_PASS + ("explain.attention",),', '    "attention": FORWARD_PASS,', "tests/explain/test_cache_key.py -k covers"),
    "block-length-off-by-one": ("explain/distractor_stats.py", "    return int(below[0]) + 1 if len(below) else n", "    return int(below[0]) + 2 if len(below) else n", "tests/explain/test_distractor_nulls.py -k block_length"),
    "sensitivity-noise-of-row-zero": ("explain/captum_metrics.py", "rows=np.full(len(inp), row)),)", "rows=None),)", "tests/explain/test_faithfulness.py -k own_noise"),
    "ranks-signed-zeros-apart": ("explain/similarity.py", "    bits = (half + np.float16(0)).view(np.uint16)", "    bits = half.view(np.uint16)", "tests/explain/test_similarity.py -k counted"),
    "ranks-ties-not-averaged": ("explain/similarity.py", "        out[i] = (below + (counts + 1) / 2)[row]", "        out[i] = (below + 1)[row]", "tests/explain/test_similarity.py -k counted"),
    "sanity-independent-by-default": ("explain/randomise.py", "DEFAULT_MODES = (\"cascade\",)", "DEFAULT_MODES = MODES", "tests/explain/test_sanity.py -k main_writes"),
    "faithfulness-random-insertion-forwards": ("explain/faithfulness_curves.py", "        return order[:, ::-1] if orders[o] == \"random\" and CURVES[c] == \"insertion\" else order", "        return order", "tests/explain/test_faithfulness.py -k random_insertion"),
    "faithfulness-images-shared-wrongly": ("explain/faithfulness_curves.py", "                packed = np.packbits(removed).tobytes()", "                packed = np.packbits(removed[:, 0]).tobytes()", "tests/explain/test_faithfulness.py"),
    "inference-copy-in-place": ("atloc/models/resnet.py", "        fast = copy.deepcopy(model)", "        fast = model", "tests/atloc/test_resnet.py -k inference_copy"),
    "json-keeps-nan": ("atloc/fileio.py", "        return obj if math.isfinite(obj) else None", "        return obj", "tests/atloc/test_fileio.py"),
    # issue 31, the release: its own split files and statistics, process_robotcar's lag, epochs, AtLoc+ LSTM, undistortion
    "release-protocol-scene-splits": ("atloc/evaluate.py", '    if protocol in PROTOCOL_SOURCES and not sequences:  # the source\'s split files, not the scene\'s', "    if False:", "tests/atloc/runs/test_release_import.py -k scored_with_the_release_protocol"),
    "release-split-comments-kept": ("atloc/data/release.py", '        if line.startswith("#") or not line.strip():', "        if not line.strip():", "tests/atloc/data/test_release.py -k recorded_values"),
    "import-ignores-stats-splits": ("atloc/data/release.py", "    return {split: release_split(path.read_text(), dataset, str(path)) for split, path in present.items()} or None", "    return None", "tests/atloc/runs/test_release_import.py -k equals_the_release_eval_loop"),
    "processed-pairing-once": ("atloc/data/pairing.py", "    return once[starts[once[:, 0]] + once[:, 1]]", "    return once", "tests/atloc/data/test_pairing.py -k processed"),
    "recorded-stats-mapnet": ("atloc/data/release_files.py", '"RobotCar/loop/pose_stats.txt": "5736292.7289502 620253.0134265 110.5609196\\n', '"RobotCar/loop/pose_stats.txt": "5736292.7439845 620252.9973381 110.5609640\\n', "tests/atloc/data/test_release.py -k recorded_values"),
    "import-epoch-plus-one": ("atloc/runs/release_import.py", '    payload = {"kind": "inference", "epoch": (trained if trained is not None else 0) - 1,', '    payload = {"kind": "inference", "epoch": (trained if trained is not None else 0),', "tests/atloc/runs/test_release_import.py -k equals_the_release_eval_loop"),
    "plus-lstm-as-plus": ("atloc/models/release_checkpoint.py", '    if found == "atloc-plus" and any(k.startswith(PLUS_LSTM) for k in state):', "    if False:", "tests/atloc/runs/test_release_import.py -k atloc_plus_around"),
    "release-undistort-float32": ("atloc/data/release_images.py", "            rgb = self.camera.undistort_as_sdk(rgb)", "            rgb = self.camera.undistort(rgb.astype(np.float32))", "tests/atloc/data/test_release.py -k undistorts_as_the_sdk"),
    "eval-line-without-caveats": ("atloc/cli/eval.py", '    unlike = "".join(f"; unlike {PROTOCOL_SOURCES.get(protocol)}: {u}" for u in metrics.get(f"unlike_{protocol}", []))', '    unlike = ""', "tests/atloc/runs/test_release_import.py -k scored_with_the_release_protocol"),
    "lstm-randn-unsaid": ("atloc/runs/release_import.py", '    if cfg.model == "atloc-lstm":', "    if False:", "tests/atloc/runs/test_release_import.py -k variant_is_inferred"),
    "import-without-scene-check": ("atloc/runs/release_import.py", "    check_test_split(data, splits, \"the release's\")\n", "", "tests/atloc/runs/test_release_import.py -k bad_inputs"),
    # issue 31, items 2-4: the distractor summary by each run's own masks, SmoothGrad's noise per (seed, row),
    # trustworthiness with neighbours from other sequences only
    "distractor-summary-first-run-area": ("explain/distractor_tables.py", "        area = run_area(table, label)  # each run's own masks: another resize or crop covers other pixels", "        area = table[\"distractor_area\"].to_numpy(np.float64)", "tests/explain/test_distractors_and_attention.py -k other_crops"),
    "distractor-control-diff-uncounted": ("explain/distractor_tables.py", "    observed = np.where(counted, table[f\"share_{label}\"].to_numpy(np.float64), np.nan)  # as the run's own ratios", "    observed = table[f\"share_{label}\"].to_numpy(np.float64)", "tests/explain/test_distractors_and_attention.py -k other_crops"),
    "distractor-jackknife-normal-quantile": ("explain/intervals.py", "    half = float(stats.t.ppf((1 + level) / 2, groups - 1)) * math.sqrt(variance)", "    half = float(stats.norm.ppf((1 + level) / 2)) * math.sqrt(variance)", "tests/explain/test_distractors_and_attention.py -k by_hand"),
    "distractor-mean-map-near-frames": ("explain/distractor_stats.py", "        weights = far & has_map[None, :]  # the far frames that have a map", "        weights = (far | True) & has_map[None, :]  # the far frames that have a map", "tests/explain/test_distractors_and_attention.py -k by_hand"),
    "smoothgrad-one-noise-for-all": ("explain/saliency_methods.py", "            with seeded(torch_seed(options.seed, int(rows[i]), SMOOTHGRAD_STREAM), x.device):", "            with seeded(options.seed, x.device):", "tests/explain/test_saliency.py -k smoothgrad"),
    "smoothgrad-seeded-by-batch-place": ("explain/saliency_methods.py", "            with seeded(torch_seed(options.seed, int(rows[i]), SMOOTHGRAD_STREAM), x.device):", "            with seeded(torch_seed(options.seed, i, SMOOTHGRAD_STREAM), x.device):", "tests/explain/test_saliency.py -k smoothgrad"),
    "smoothgrad-sequence-rows-dropped": ("explain/saliency.py", "        attr = method.attribute(model, x, target, truth, options, rows=chunk)", "        attr = method.attribute(model, x, target, truth, options)", "tests/explain/test_saliency.py -k seeded_by_their_rows"),
    "trust-other-sequences-not-left-out": ("explain/embedding_maps.py", "\"trust_features_other\": np.array(trust(data.t_true, data.features, groups=groups)),", "\"trust_features_other\": np.array(trust(data.t_true, data.features)),", "tests/explain/test_embeddings.py -k cli_with_only_runs"),
    "trust-own-group-in-input-ranks": ("explain/embedding_metrics.py", "        distance[groups[:, None] == groups[None, :]] = np.inf  # its own group's points rank last, never counted\n", "", "tests/explain/test_embedding_metrics.py -k definition"),
    "trust-normaliser-of-all-points": ("explain/embedding_metrics.py", "    worst = int(np.sum(k * (2 * candidates - 3 * k + 1)))", "    worst = n * k * (2 * n - 3 * k - 1)", "tests/explain/test_embedding_metrics.py -k definition"),
    # geomapnet's PoseNet and MapNet: the import, its statistics and the whole-image protocol
    "geomapnet-loop-pose-stats-release": ("atloc/data/geomapnet.py", '"RobotCar/loop/pose_stats.txt": "5736292.7439845 620252.9973381 110.5609640\\n', '"RobotCar/loop/pose_stats.txt": "5736292.7289502 620253.0134265 110.5609196\\n', "tests/atloc/data/test_geomapnet.py"),
    "geomapnet-7scenes-pose-stats-unread": ("atloc/data/geomapnet.py", '    pose_mean, pose_std = read_positive_stats(folder / "pose_stats.txt", "the std")', "    pose_mean, pose_std = (0.0,) * 3, (1.0,) * 3", "tests/atloc/data/test_geomapnet.py"),
    "geomapnet-eval-crops": ("atloc/evaluate.py", "    dataset = opened.dataset(images, progress=progress, whole_image=protocol in WHOLE_IMAGE_PROTOCOLS)", "    dataset = opened.dataset(images, progress=progress)", "tests/atloc/runs/test_geomapnet_import.py -k equals"),
    "geomapnet-whole-image-cropped": ("atloc/runs/data.py", "PoseDataset(index, store, stats.pose, None if whole_image else data.crop_size, train=train,", "PoseDataset(index, store, stats.pose, data.crop_size, train=train,", "tests/atloc/runs/test_geomapnet_import.py -k equals"),
    "geomapnet-protocol-unsaid": ("atloc/evaluate.py", '    whole = " without crop" if protocol in WHOLE_IMAGE_PROTOCOLS else ""', '    whole = ""', "tests/atloc/runs/test_geomapnet_import.py -k equals"),
    "geomapnet-pose-stats-ignored": ("atloc/runs/geomapnet_import.py", "    pose = PoseStats(files.pose_mean, files.pose_std)", "    pose = PoseStats.identity()", "tests/atloc/runs/test_geomapnet_import.py -k equals"),
    "geomapnet-robotcar-gt-sdk": ("atloc/evaluate.py", "    imported = protocol in PROTOCOL_SOURCES  # the release's RobotCar loader", "    imported = protocol == \"release\"  # the release's RobotCar loader", "tests/atloc/runs/test_geomapnet_import.py -k robotcar"),
    "geomapnet-scene-splits": ("atloc/runs/release_import.py", '    if provenance is not None and provenance.get("protocol", "release") == protocol:', "    if False:", "tests/atloc/runs/test_geomapnet_import.py -k robotcar"),
    "geomapnet-mapnet-prefix-kept": ("atloc/runs/geomapnet_import.py", "for p in (PARALLEL_PREFIX, MAPNET_PREFIX) if", "for p in (PARALLEL_PREFIX,) if", "tests/atloc/runs/test_geomapnet_import.py -k prefixes"),
    "geomapnet-model-unchecked": ("atloc/runs/geomapnet_import.py", "    if name is not None and name != found:", "    if False:", "tests/atloc/runs/test_geomapnet_import.py -k bad_inputs"),
    "geomapnet-extra-keys-unnamed": ("atloc/runs/geomapnet_import.py", "    extra = [k for k in state if k not in expected]", "    extra = []", "tests/atloc/runs/test_geomapnet_import.py -k bad_inputs"),
    # issue 32: the model protocol and MS-Transformer
    "protocol-plus-stages-unprefixed": ("atloc/models/atloc.py", 'return [(stage, tuple(f"atlocplus.{m}" for m in mods))', 'return [(stage, tuple(f"{m}" for m in mods))', "tests/test_model_protocol.py -k answers_the_protocol"),
    "protocol-layer-sizes-unmeasured": ("atloc/models/protocol.py", "                    sizes.setdefault(name, tuple(out.shape[-2:]))", "                    sizes.setdefault(name, (7, 7))", "tests/test_model_protocol.py -k answers_the_protocol"),
    "ms-heads-of-scene-zero": ("atloc/models/ms_regressor.py", "        scene = torch.full((attended.shape[0],), self.scene, dtype=torch.long, device=attended.device)", "        scene = torch.full((attended.shape[0],), 0, dtype=torch.long, device=attended.device)", "tests/atloc/models/test_ms_regressor.py -k are_the_networks"),
    "ms-encoder-one-map": ("atloc/models/ms_regressor.py", "        encoder = torch.cat([parts.backbone_t.mean(dim=(2, 3)), parts.backbone_rot.mean(dim=(2, 3))], dim=1)", "        encoder = parts.backbone_t.mean(dim=(2, 3))", "tests/atloc/models/test_ms_regressor.py -k are_the_networks"),
    "torchvision-crop-floor": ("atloc/data/transforms.py", "            return int(round((height - size) / 2.0)), int(round((width - size) / 2.0))", "            return (height - size) // 2, (width - size) // 2", "tests/atloc/runs/test_ms_transformer_import.py -k torchvision_rounds"),
    "ms-labels-unchecked": ("atloc/runs/ms_transformer_import.py", "    if checked is not None and (checked[\"max_position_difference_m\"] > LABEL_TOLERANCE[0]", "    if False and (checked[\"max_position_difference_m\"] > LABEL_TOLERANCE[0]", "tests/atloc/runs/test_ms_transformer_import.py -k checked_against"),
    "spatial-maps-nearest": ("explain/attention.py", 'mode="bilinear", align_corners=False)[:, 0]\n    up = up.clamp_min(0)', 'mode="nearest")[:, 0]\n    up = up.clamp_min(0)', "tests/atloc/runs/test_ms_transformer_import.py -k spatial_attention"),
    # issue 33 item 4, the standard tables: recall at thresholds (strict, as hloc), its defaults, --recall, the paper's layout
    "recall-at-or-equal": ("atloc/standard_tables.py", "float(np.mean((t_err < t) & (r_err < r)))", "float(np.mean((t_err <= t) & (r_err <= r)))", "tests/atloc/test_standard_tables.py -k exactly_on"),
    "recall-either-threshold": ("atloc/standard_tables.py", "float(np.mean((t_err < t) & (r_err < r)))", "float(np.mean((t_err < t) | (r_err < r)))", "tests/atloc/test_standard_tables.py -k exactly_on"),
    "recall-sequence-of-all-frames": ("atloc/pose_metrics.py", '"recall": recall_at(t_err[m], r_err[m], recall)}', '"recall": recall_at(t_err, r_err, recall)}', "tests/atloc/test_standard_tables.py -k per_sequence"),
    "recall-7scenes-outdoor-default": ("atloc/data/sevenscenes.py", '    tables=StandardTables(\n        SEVEN_SCENES_5CM_5DEG,', '    tables=StandardTables(\n        HLOC_OUTDOOR,', "tests/atloc/test_standard_tables.py -k default_thresholds"),
    "recall-given-ignored": ("atloc/evaluate.py", "    thresholds = recall_thresholds(opened.kind, recall)\n", "    thresholds = recall_thresholds(opened.kind)\n", "tests/atloc/test_standard_tables.py -k predictions_csvs"),
    "recall-pairs-unchecked": ("atloc/standard_tables.py", "    if not (math.isfinite(t) and math.isfinite(r) and t > 0 and r > 0):", "    if False:", "tests/atloc/test_standard_tables.py -k malformed"),
    "recall-pair-twice": ("atloc/standard_tables.py", "        if pair in pairs[:i]:", "        if False:", "tests/atloc/test_standard_tables.py -k default_thresholds"),
    "paper-table-mean-for-median": ("atloc/standard_tables.py", '"t_m": overall[f"{stat}_t_m"], "r_deg": overall[f"{stat}_r_deg"]}', '"t_m": overall["mean_t_m"], "r_deg": overall["mean_r_deg"]}', "tests/atloc/test_standard_tables.py -k 7scenes_table"),
    "paper-table-rotation-first": ("atloc/standard_tables.py", 'f"{r[\'t_m\']:.2f} m, {r[\'r_deg\']:.2f}°"', 'f"{r[\'r_deg\']:.2f}°, {r[\'t_m\']:.2f} m"', "tests/atloc/test_standard_tables.py -k robotcar_table"),
    # issue 33 items 1, 2: the dataset-format registry's decisions, the Cambridge reader and writer
    "cambridge-rotation-not-inverted": ("atloc/data/cambridge.py", "    return make_pose(np.swapaxes(quat_to_matrix(q_world_to_camera), -1, -2), centres)", "    return make_pose(quat_to_matrix(q_world_to_camera), centres)", "tests/atloc/data/test_cambridge.py -k inverses"),
    "cambridge-quaternion-xyzw": ("atloc/data/cambridge.py", "        out.append((image, lineno, values[:3], values[3:] / norm))", "        out.append((image, lineno, values[:3], values[[4, 5, 6, 3]] / norm))", "tests/atloc/data/test_cambridge.py -k inverses"),
    "cambridge-quaternion-not-normalised": ("atloc/data/cambridge.py", "        out.append((image, lineno, values[:3], values[3:] / norm))", "        out.append((image, lineno, values[:3], values[3:]))", "tests/atloc/data/test_cambridge.py -k inverses"),
    "cambridge-quaternion-norm-unchecked": ("atloc/data/cambridge.py", "        if not QUATERNION_NORM[0] <= norm <= QUATERNION_NORM[1]:", "        if False:", "tests/atloc/data/test_cambridge.py -k bad_line"),
    "cambridge-nan-unchecked": ("atloc/data/cambridge.py", "        if not np.isfinite(values).all():", "        if False:", "tests/atloc/data/test_cambridge.py -k bad_line"),
    "cambridge-frames-unsorted": ("atloc/data/cambridge.py", "    kept = [kept[k] for k in order]\n", "", "tests/atloc/data/test_cambridge.py -k inverses"),
    "cambridge-header-unchecked": ("atloc/data/cambridge.py", "            if _looks_like_frame(line):", "            if False:", "tests/atloc/data/test_cambridge.py -k header"),
    "cambridge-far-frames-kept": ("atloc/data/cambridge.py", "    far = np.flatnonzero(dist > max_distance_m)", "    far = np.flatnonzero(dist < 0)", "tests/atloc/data/test_cambridge.py -k far"),
    "cambridge-skips-uncounted": ("atloc/data/cambridge.py", "image_paths=paths, poses=poses, dropped=len(rows) - len(kept))", "image_paths=paths, poses=poses, dropped=0)", "tests/atloc/data/test_cambridge.py -k far"),
    "cambridge-missing-image-unchecked": ("atloc/data/cambridge.py", "            if not p.is_file():\n                raise DatasetError(f\"lists image", "            if False:\n                raise DatasetError(f\"lists image", "tests/atloc/data/test_cambridge.py -k missing_on_disk"),
    "cambridge-other-files-unread": ("atloc/data/cambridge.py", "        others = iter(other_pose_files(scene_dir, split))", "        others = iter(())", "tests/atloc/data/test_cambridge.py -k file_that_lists"),
    "cambridge-nvm-focal-unscaled": ("atloc/data/cambridge.py", "        focal = (nvm * width / NATIVE_SIZE[0] if nvm is not None", "        focal = (nvm if nvm is not None", "tests/atloc/data/test_cambridge.py -k intrinsics"),
    "cambridge-writer-camera-to-world": ("atloc/data/synth/writers.py", "    q = rotation_quaternion(T[:3, :3].T)", "    q = rotation_quaternion(T[:3, :3])", "tests/atloc/data/test_synth_cambridge.py -k is_the"),
    "format-normalisation-ignored": ("atloc/runs/data.py", "    normalises = dataset_format(index.kind).normalises_translation", "    normalises = False", "tests/atloc/data/test_synth_cambridge.py -k defaults"),
    "format-jitter-default-ignored": ("atloc/runs/data.py", "else dataset_format(index.kind).jitter_default", "else False", "tests/atloc/data/test_synth_cambridge.py -k defaults"),
    "format-frame-id-column": ("atloc/evaluate.py", "    id_name = dataset_format(index.kind).frame_id_name", "    id_name = \"frame\"", "tests/atloc/train/test_train.py tests/explain/test_cambridge_runs.py -k eval"),
    "format-paper-aliases-ignored": ("atloc/data/readers.py", "    return merged_aliases(declared, dataset_format(kind).paper_aliases)", "    return declared", "tests/views/test_trajectory.py tests/atloc/data/test_readers.py"),
    "format-scan-misses-comparators": ("tests/test_format_registry.py", "            for operand in (node.left, *node.comparators):", "            for operand in (node.left,):", "tests/test_format_registry.py -k sees"),
    "no-such-sequence-untyped": ("atloc/data/scene.py", "raise NoSuchSequence(missing.format", "raise DatasetError(missing.format", "tests/explain/test_cache.py -k unknown_sequence"),
    "predictions-columns-swapped": ("atloc/runs/predictions.py", "VALUE_COLUMNS = TRUE_COLUMNS + PREDICTED_COLUMNS + ERROR_COLUMNS", "VALUE_COLUMNS = PREDICTED_COLUMNS + TRUE_COLUMNS + ERROR_COLUMNS", "tests/atloc/runs/test_predictions.py"),
    "stem-not-read-back": ("atloc/data/aliases.py", "    return rest if rest and (aliases or {}).get(alias) == rest else stem", "    return stem", "tests/atloc/runs/test_predictions.py -k stem"),
    "command-drops-main-status": ("atloc/command.py", "        return result if isinstance(result, int) and not isinstance(result, bool) else 0", "        return 0", "tests/atloc/test_command.py -k status"),
    "seq-flag-arity-lost": ("atloc/command.py", 'nargs="+" if many else None', 'nargs=None', "tests/atloc/test_command.py -k shared_flags"),
    "prog-names-main": ("atloc/command.py", "        return spec.name if spec is not None else name", "        return name", "tests/atloc/test_command.py -k names_the_module"),
}

def _ignore(folder: str, names: list[str]) -> list[str]:
    """What not to copy: git, caches, and the generated data/ and runs/ at the top."""
    top = Path(folder) == SRC
    return [n for n in names if n in (".git", "__pycache__", ".pytest_cache", ".hypothesis") or n.endswith(".egg-info")
            or (top and n in ("data", "runs", "cache"))]


def check(name: str, scratch: Path) -> bool:
    """Apply mutation ``name`` to a copy under ``scratch``, run its tests; True when they fail (caught)."""
    file, old, new, tests = MUTATIONS[name]
    dst = scratch / name
    if dst.exists():
        shutil.rmtree(dst)
    shutil.copytree(SRC, dst, ignore=_ignore)
    try:
        p = dst / file
        s = p.read_text()
        if s.count(old) != 1:
            raise SystemExit(f"{name}: the code to mutate occurs {s.count(old)} times in {file} (stale entry)")
        s = s.replace(old, new)
        if "contextlib.nullcontext" in new and "import contextlib" not in s:
            s = s.replace("\nfrom __future__ import annotations\n", "\nfrom __future__ import annotations\n\nimport contextlib\n", 1)
        p.write_text(s)
        env = {**os.environ, "PYTHONPATH": str(dst)}
        r = subprocess.run([sys.executable, "-m", "pytest", "-q", "-x", "-p", "no:cacheprovider", *tests.split()],
                           cwd=dst, env=env, capture_output=True, text=True, timeout=1500)
        lines = [line for line in r.stdout.splitlines() if line.strip()]
        last = lines[-1] if lines else r.stderr[-200:]
        caught = r.returncode != 0
        print(f"{name:28s} {'caught' if caught else 'MISSED'}  ({tests}: {last})", flush=True)
        return caught
    finally:
        shutil.rmtree(dst, ignore_errors=True)


def stale(names: list[str] | None = None) -> dict[str, int]:
    """The entries whose code to mutate does not occur exactly once in its file now: name -> how often it does
    (the code was rewritten and the entry not; its tests then guard nothing)."""
    out = {}
    for name in names or list(MUTATIONS):
        file, old, _, _ = MUTATIONS[name]
        path = SRC / file
        count = path.read_text().count(old) if path.is_file() else 0
        if count != 1:
            out[name] = count
    return out


def main(names: list[str], scratch: Path) -> int:
    scratch.mkdir(parents=True, exist_ok=True)
    missed = [n for n in names if not check(n, scratch)]
    print(f"{len(names) - len(missed)} of {len(names)} mutations caught" + (f"; missed: {missed}" if missed else ""))
    return 1 if missed else 0


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("names", nargs="*", choices=[[], *MUTATIONS], metavar="NAME",
                        help=f"mutations to try (default: all): {', '.join(MUTATIONS)}")
    parser.add_argument("--scratch", type=Path, default=Path("/tmp/atloc-mutations"))
    parser.add_argument("--stale", action="store_true",
                        help="only list the entries whose code no longer occurs exactly once (seconds, no tests run)")
    args = parser.parse_args()
    if args.stale:
        found = stale(args.names or None)
        for name, count in found.items():
            print(f"{name}: the code to mutate occurs {count} times in {MUTATIONS[name][0]}")
        print(f"{len(found)} stale entries")
        sys.exit(1 if found else 0)
    sys.exit(main(args.names or list(MUTATIONS), args.scratch))
