"""Run a model over a data set and evaluate it: depth, regions, sparsification, poses, report.

Ground truth (the contract with the data-set loaders): when ``clip.meta`` holds ``"eval_depth"``
(a native-resolution ``[h0, w0]`` map, as KITTI and Cityscapes provide), the evaluation happens
there. The model's image covers the box ``clip.meta["eval_box"] = (top, left, height, width)`` of
the native image (default: all of it); the prediction, sigma and entropy are resized bilinearly
(``align_corners=False``, OpenCV's ``INTER_LINEAR`` as the published scripts use) into that box,
and pixels outside it are not evaluated. ``clip.meta["eval_dynamic"]`` is the native-resolution
moving-object mask when present. Otherwise ``clip.depth`` is evaluated at model resolution, with
``clip.dynamic`` as the moving-object mask. Pose errors use ``clip.poses`` unless ``clip.meta["poses_valid"]``
is false (no ground-truth poses) or they are not finite. Sigma's calibration: :mod:`.calibration`.
"""

from __future__ import annotations

import inspect
import json
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from ..utils.atomic import atomic_directory, atomic_write_text, json_ready
from .calibration import CalibrationAccumulator
from .describe import model_description
from .metrics import align_prediction, compute_errors, evaluation_mask, mean_metrics
from .poses import five_point_shares, pose_errors, summarize_pose_errors
from .protocols import Protocol, protocol_for
from .sparsification import SPARSIFICATION_METRICS, curve_area, mean_sparsification, sparsification


@dataclass
class Sample:
    """What the report shows of one clip (numpy arrays, display-ready).

    Attributes:
        name: a label (data set, sequence, frame).
        image: ``[H, W, 3]`` uint8 keyframe.
        depth: ``[H, W]`` scale-aligned prediction (metres) at model resolution.
        gt: ``[h, w]`` ground truth at evaluation resolution (0 = none).
        error: ``[h, w]`` abs rel error of the aligned prediction, NaN where not evaluated.
        sigma: ``[H, W]`` learned uncertainty (metres) or None.
        entropy: ``[H, W]`` entropy (nats).
    """

    name: str
    image: np.ndarray
    depth: np.ndarray
    gt: np.ndarray
    error: np.ndarray
    sigma: np.ndarray | None
    entropy: np.ndarray


def _tensor(value, name: str) -> torch.Tensor:
    if isinstance(value, np.ndarray):
        value = torch.from_numpy(np.ascontiguousarray(value))
    if not isinstance(value, torch.Tensor):
        raise ValueError(f"{name}: expected a tensor or array, got {type(value).__name__}")
    return value.detach().cpu()


def _box(meta_box, shape: tuple[int, int]) -> tuple[float, float, float, float]:
    box = tuple(float(v) for v in meta_box)
    if len(box) != 4 or box[2] <= 0 or box[3] <= 0:
        raise ValueError(f"meta['eval_box']: expected (top, left, height, width) with a positive size, got {meta_box}")
    return box


def box_mask(box: tuple[float, float, float, float], shape: tuple[int, int]) -> torch.Tensor:
    """``[h, w]`` bool: native pixels whose centre lies inside the box ``(top, left, height, width)``.

    Box coordinates are edge coordinates (0 = the image's outer edge), so pixel i's centre is at i + 0.5.

    Example:
        >>> box_mask((0.5, 0, 2, 3), (4, 3)).sum(dim=1).tolist()
        [3, 3, 0, 0]
    """
    top, left, bh, bw = box
    rows = torch.arange(shape[0], dtype=torch.float64) + 0.5
    cols = torch.arange(shape[1], dtype=torch.float64) + 0.5
    r = (rows >= top) & (rows < top + bh)
    c = (cols >= left) & (cols < left + bw)
    return r[:, None] & c[None, :]


def resize_into_box(values: torch.Tensor, box: tuple[float, float, float, float],
                    shape: tuple[int, int]) -> torch.Tensor:
    """Resample ``values [H, W]`` bilinearly onto the native pixels of the box ``(top, left, height, width)``.

    The box is in native edge coordinates and may be fractional (a loader's exact
    :meth:`~deepv2cd.data.view.ModelView.eval_box`). Native pixels outside it are 0. For a box of
    whole pixels this equals ``F.interpolate(..., mode="bilinear", align_corners=False)`` to the
    box's size, which is OpenCV's ``cv2.resize(..., INTER_LINEAR)`` for upsampling, as the published
    evaluation scripts use.

    Example:
        >>> resize_into_box(torch.ones(2, 2), (1, 0, 2, 4), (4, 4)).sum().item()
        8.0
    """
    top, left, bh, bw = box
    v = values.detach().cpu().to(torch.float64)
    if tuple(v.shape) == tuple(shape) and tuple(box) == (0.0, 0.0, float(shape[0]), float(shape[1])):
        return v
    rows = torch.arange(shape[0], dtype=torch.float64) + 0.5
    cols = torch.arange(shape[1], dtype=torch.float64) + 0.5
    # Normalised coordinates of each native pixel centre in the model image (align_corners=False).
    gy = (rows - top) / bh * 2 - 1
    gx = (cols - left) / bw * 2 - 1
    grid = torch.stack(torch.broadcast_tensors(gx[None, :], gy[:, None]), dim=-1)[None]
    # Border padding clamps the sample position to the outer pixel centres, as resize does at edges.
    out = F.grid_sample(v[None, None], grid, mode="bilinear", padding_mode="border", align_corners=False)[0, 0]
    return torch.where(box_mask(box, shape), out, torch.zeros_like(out))


def ground_truth(clip) -> tuple[torch.Tensor, torch.Tensor, tuple, torch.Tensor | None, str]:
    """The ground truth a clip is evaluated against.

    Returns:
        ``(gt [h, w] float64 metres, inside [h, w] bool (the model's view), box (top, left, height,
        width), dynamic [h, w] bool or None, kind)`` with ``kind`` "native" or "model".
    """
    meta = clip.meta if isinstance(clip.meta, dict) else {}
    if meta.get("eval_depth") is not None:
        gt = _tensor(meta["eval_depth"], "meta['eval_depth']").to(torch.float64)
        if gt.dim() != 2:
            raise ValueError(f"meta['eval_depth']: expected [h, w], got {list(gt.shape)}")
        shape = tuple(gt.shape)
        box = _box(meta.get("eval_box", (0, 0, *shape)), shape)
        dyn = meta.get("eval_dynamic")
        if dyn is not None:
            dyn = _tensor(dyn, "meta['eval_dynamic']").to(torch.bool)
            if dyn.shape != gt.shape:
                raise ValueError(f"meta['eval_dynamic']: expected {list(gt.shape)}, got {list(dyn.shape)}")
        return gt, box_mask(box, shape), box, dyn, "native"
    gt = clip.depth.detach().cpu().to(torch.float64)
    h, w = gt.shape
    dyn = None if clip.dynamic is None else clip.dynamic.detach().cpu().to(torch.bool)
    return gt, torch.ones(h, w, dtype=torch.bool), (0.0, 0.0, float(h), float(w)), dyn, "model"


def _clip_name(meta, index: int) -> str:
    parts = [str(meta[k]) for k in ("dataset", "sequence", "frame") if k in meta] if isinstance(meta, dict) else []
    return " / ".join(parts) if parts else f"clip {index}"


def _image_uint8(images: torch.Tensor) -> np.ndarray:
    return images[0].detach().cpu().permute(1, 2, 0).clamp(0, 255).round().to(torch.uint8).numpy()


class _Accumulator:
    """Per-image results, averaged at the end (every metric is per image, then the mean)."""

    def __init__(self, protocol: Protocol):
        self.protocol = protocol
        self.depth: list[dict] = []
        self.regions: dict[str, list[dict]] = {"dynamic": [], "static": [], "all": []}
        self.region_pixels = {"dynamic": 0, "static": 0, "all": 0}
        self.sparse: dict[str, list[dict]] = {"sigma": [], "entropy": []}
        self.sparse_regions: dict[str, dict[str, list[dict]]] = {}
        self.poses: list[dict] = []
        self.constant: list[dict] = []  # a constant depth, scaled as the predictions are: the reference to beat
        self.scales: list[float] = []
        self.skipped = 0
        self.calibration = CalibrationAccumulator()

    def add(self, pred, clip) -> Sample | None:
        p = self.protocol
        gt, inside, box, dyn, kind = ground_truth(clip)
        shape = tuple(gt.shape)
        depth = resize_into_box(pred.depth[0], box, shape)
        valid = evaluation_mask(gt[None], inside[None], p.min_depth, p.max_depth, p.crop)[0]
        if not valid.any():
            self.skipped += 1
            return None
        aligned, scale = align_prediction(depth[None], gt[None], valid[None], p.scaling, p.min_depth, p.max_depth,
                                          p.clamp_before_scaling)
        aligned = aligned[0]
        self.scales.append(float(scale[0]))
        self.depth.append(compute_errors(gt[valid], aligned[valid]))
        if p.scaling != "none":
            flat = align_prediction(torch.ones_like(depth)[None], gt[None], valid[None], p.scaling, p.min_depth,
                                    p.max_depth, p.clamp_before_scaling)[0][0]
            self.constant.append(compute_errors(gt[valid], flat[valid]))

        if dyn is not None:
            for name, region in (("dynamic", valid & dyn), ("static", valid & ~dyn), ("all", valid)):
                self.region_pixels[name] += int(region.sum())
                if region.any():
                    self.regions[name].append(compute_errors(gt[region], aligned[region]))

        uncertainties = {"entropy": pred.entropy[0]}
        if pred.sigma is not None:
            uncertainties["sigma"] = pred.sigma[0]
        for name, u in uncertainties.items():
            u_e = resize_into_box(u, box, shape)
            if name == "sigma":  # metres of the model's depth: the depth's scale applies
                self.calibration.add(aligned, gt, u_e * scale[0], mask=valid)
            self.sparse[name].append(sparsification(aligned, gt, u_e, mask=valid, steps=p.steps, keep=p.keep))
            if dyn is not None:
                for region_name, region in (("dynamic", valid & dyn), ("static", valid & ~dyn)):
                    if region.any():
                        self.sparse_regions.setdefault(region_name, {}).setdefault(name, []).append(
                            sparsification(aligned, gt, u_e, mask=region, steps=p.steps, keep=p.keep))

        meta = clip.meta if isinstance(clip.meta, dict) else {}
        gt_poses = clip.poses
        if (pred.poses is not None and meta.get("poses_valid", True) and gt_poses is not None
                and torch.isfinite(gt_poses).all()):
            self.poses.append(pose_errors(pred.poses[0].detach().cpu(), gt_poses.detach().cpu()))

        error = torch.full(shape, float("nan"), dtype=torch.float64)
        error[valid] = (aligned[valid] - gt[valid]).abs() / gt[valid]
        s = float(scale[0]) if math.isfinite(float(scale[0])) else 1.0
        model_depth = pred.depth[0].detach().cpu().double() * s
        model_depth = model_depth.clamp(p.min_depth, p.max_depth)
        return Sample(
            name="",
            image=_image_uint8(clip.images),
            depth=model_depth.numpy(),
            gt=gt.numpy(),
            error=error.numpy(),
            sigma=None if pred.sigma is None else pred.sigma[0].detach().cpu().double().numpy(),
            entropy=pred.entropy[0].detach().cpu().double().numpy(),
        )

    def _sparsification_block(self, per_image: list[dict]) -> dict:
        agg = mean_sparsification(per_image, self.protocol.steps, self.protocol.keep)
        block = {m: {"curve": agg[m]["curve"], "ause": agg[m]["ause"], "aurg": agg[m]["aurg"], "full": agg[m]["full"]}
                 for m in SPARSIFICATION_METRICS}
        block["keep"] = agg["keep"]
        block["images"] = agg["images"]
        return block, agg

    def results(self) -> dict:
        p = self.protocol
        out: dict[str, Any] = {"depth": mean_metrics(self.depth)}
        out["constant_depth"] = mean_metrics(self.constant) if self.constant else {}
        out["regions"] = {}
        if any(self.regions.values()):
            for name, rows in self.regions.items():
                r = mean_metrics(rows)
                r["images"] = len(rows)
                r["pixels"] = self.region_pixels[name]
                out["regions"][name] = r

        primary = "sigma" if self.sparse["sigma"] else "entropy"
        sparse: dict[str, Any] = {"removed": [t / p.steps for t in range(p.steps)]}
        primary_agg = None
        for name in ("sigma", "entropy"):
            if self.sparse[name]:
                sparse[name], agg = self._sparsification_block(self.sparse[name])
                if name == primary:
                    primary_agg = agg
            else:
                sparse[name] = None
        # Oracle and random do not depend on the uncertainty: take them from the primary one.
        sparse["oracle"], sparse["random"] = {}, {}
        for m in SPARSIFICATION_METRICS:
            full = primary_agg[m]["full"]
            oracle_area = curve_area(primary_agg[m]["oracle"], p.steps)
            sparse["oracle"][m] = {"curve": primary_agg[m]["oracle"], "ause": 0.0, "aurg": full - oracle_area,
                                   "full": full}
            # The expected curve of a random ranking is flat; its area is the full metric itself,
            # which is what mono-uncertainty's AURG subtracts from.
            sparse["random"][m] = {"curve": primary_agg[m]["random"], "ause": full - oracle_area, "aurg": 0.0,
                                   "full": full}
        out["sparsification"] = sparse
        out["filtered"] = primary_agg["keep"]
        out["filtered_by"] = primary

        out["sparsification_regions"] = {}
        for region_name, by_unc in self.sparse_regions.items():
            out["sparsification_regions"][region_name] = {}
            for name, rows in by_unc.items():
                block, agg = self._sparsification_block(rows)
                block["oracle"] = {m: agg[m]["oracle"] for m in SPARSIFICATION_METRICS}
                out["sparsification_regions"][region_name][name] = block

        out["calibration"] = self.calibration.results()
        out["poses"] = summarize_pose_errors(self.poses) if self.poses else {}
        out["count"] = len(self.depth)
        out["skipped"] = self.skipped
        finite = [s for s in self.scales if math.isfinite(s)]
        out["scale"] = {"median": float(np.median(finite)) if finite else float("nan"),
                        "std_over_median": float(np.std(np.array(finite) / np.median(finite))) if finite else
                        float("nan")}
        return out


def _check_out_dir(out_dir, overwrite: bool) -> None:
    path = Path(out_dir)
    if path.exists() and not overwrite and (not path.is_dir() or any(path.iterdir())):
        raise FileExistsError(f"{path}: output folder exists and is not empty (choose another --out)")


def evaluate(model, dataset, protocol: Protocol | str, out_dir: str | os.PathLike | None = None,
             limit: int | None = None, iterations: int | None = None, device: str | torch.device = "cpu",
             report: bool = True, samples: int = 4, progress: bool = True, model_info: dict | None = None,
             run_info: dict | None = None, overwrite: bool = False, precision: str = "auto",
             refine_poses: bool | None = None, known_poses: bool = False, pose_source: str | None = None) -> dict:
    """Evaluate ``model`` on ``dataset`` with ``protocol`` and write ``metrics.json`` (and a report).

    Args:
        model: has ``predict(images [1, N, 3, H, W], intrinsics [1, 4], iterations=...)`` returning
            a :class:`~deepv2cd.models.Prediction` (depth, sigma or None, entropy, poses, metres)
            and ``config`` (``height``, ``width``, ``frames``, ``iterations``, ...).
        dataset: a map-style data set of :class:`~deepv2cd.data.Clip` (one clip per item).
        protocol: a :class:`~.protocols.Protocol` or a data-set name (:func:`~.protocols.protocol_for`).
        out_dir: output folder, built under a temporary name and renamed at the end (None: write
            nothing, only return the results).
        limit: evaluate only the first ``limit`` clips.
        iterations: inference iterations (default: ``model.config.iterations``).
        device: where the model runs.
        report: also write ``report.md``, ``report.html`` and their images.
        samples: how many clips the report shows.
        progress: show a progress bar.
        model_info: overrides the model description written to ``metrics.json`` ("model").
        run_info: extra settings written into ``metrics.json``'s "protocol" (data set root, split, ...).
        overwrite: replace an existing, non-empty ``out_dir``.
        precision: ``"auto"``, ``"fp32"`` or ``"bf16"`` for models whose ``predict`` takes it
            (:meth:`~deepv2cd.DeepV2cD.predict`); the precision used is written to ``metrics.json``.
        refine_poses: pose refinement on or off (None: the model's); written as ``protocol.pose_refinement``.
        known_poses: give the model each clip's ground-truth poses (``predict(..., poses=...)``): the
            depth with known poses, as DeepV2D's tables report it; no pose errors then.
        pose_source: ``"five-point"`` or ``"network"`` (None: the model's default); written as
            ``protocol.pose_source`` with the share of neighbours the five-point poses posed.

    Returns:
        The ``metrics.json`` content: ``{"protocol", "depth", "regions", "sparsification",
        "filtered", "poses", "count", "model", ...}``.

    Raises:
        ValueError: an empty data set, or no clip with ground truth in the protocol's range.
        FileExistsError: ``out_dir`` exists and is not empty (and ``overwrite`` is false).

    Example:
        >>> results = evaluate(model, SynthDrive.split("test"), "synthdrive", "eval_out")   # doctest: +SKIP
        >>> results["depth"]["abs_rel"]                                                    # doctest: +SKIP
    """
    from tqdm.auto import tqdm

    if isinstance(protocol, str):
        protocol = protocol_for(protocol)
    if out_dir is not None:
        _check_out_dir(out_dir, overwrite)
    n = len(dataset)
    if limit is not None:
        if limit <= 0:
            raise ValueError(f"limit: expected a positive number of clips, got {limit}")
        n = min(n, limit)
    if n == 0:
        raise ValueError(f"dataset: nothing to evaluate, the {protocol.name} split is empty")
    config = getattr(model, "config", None)
    if iterations is None:
        iterations = getattr(config, "iterations", None)
    if hasattr(model, "to"):
        model = model.to(device)
    if hasattr(model, "eval"):
        model.eval()

    from ..models.precision import resolve_precision
    from ..predict import pose_refinement_label, pose_refinement_used, pose_source_used, predict_options

    takes = inspect.signature(model.predict).parameters
    if not known_poses:
        pose_source = pose_source_used(model, pose_source)
    options = predict_options(model, precision, refine_poses, None if known_poses else pose_source)
    if known_poses and "poses" not in takes:
        raise ValueError(f"known_poses: {type(model).__name__}.predict takes no known poses")
    takes_precision = "precision" in options
    refining = not known_poses and pose_refinement_used(model, refine_poses)
    takes_alignment = "alignment_images" in takes and (refining or pose_source == "five-point")
    if takes_precision:
        device_type = next(model.parameters()).device if hasattr(model, "parameters") else torch.device(device)
        options["precision"] = precision = resolve_precision(precision, device_type)
    acc = _Accumulator(protocol)
    shown: list[Sample] = []
    frames, size, undistorted, alignment_size, five_point = None, None, set(), None, []
    for i in tqdm(range(n), desc=f"eval {protocol.name}", unit="clip", disable=not progress):
        clip = dataset[i]
        frames, size = clip.num_frames, clip.size
        undistorted.add(clip.meta.get("undistorted"))  # TUM RGB-D: the lens distortion taken out or not
        kwargs = dict(options) if iterations is None else {"iterations": iterations, **options}
        if known_poses:
            if not clip.meta.get("poses_valid", True) or not torch.isfinite(clip.poses).all():
                raise ValueError(f"known_poses: clip {i} ({_clip_name(clip.meta, i)}) has no ground-truth poses")
            kwargs["poses"] = clip.poses[None].to(device)
        elif "alignment_images" in clip.meta and takes_alignment:  # the loader's larger frames for the poses
            kwargs["alignment_images"] = clip.meta["alignment_images"][None].to(device)
            alignment_size = list(clip.meta["alignment_images"].shape[-2:])
        with torch.inference_mode():
            pred = model.predict(clip.images[None].to(device), clip.intrinsics[None].to(device), **kwargs)
        five_point += [r for rows in (getattr(pred, "five_point", None) or []) for r in rows]
        sample = acc.add(pred, clip)
        if sample is not None and len(shown) < samples:
            sample.name = _clip_name(clip.meta, i)
            shown.append(sample)
    if not acc.depth:
        raise ValueError(f"dataset: none of the {n} clips has ground truth in ({protocol.min_depth}, "
                         f"{protocol.max_depth}) m inside the evaluated region")

    results = acc.results()
    if known_poses:  # the poses returned are the ones given
        results["poses"] = {}
    proto = protocol.to_dict()
    proto.update({
        "iterations": iterations,
        "precision": precision if takes_precision else None,
        "pose_refinement": "none" if known_poses else pose_refinement_label(model, refine_poses),
        "poses_given": "ground truth" if known_poses else None,
        "pose_source": None if known_poses else pose_source,
        **five_point_shares(five_point),  # and the share of them from tracked corners
        "frames": frames,
        "size": list(size) if size else None,
        "alignment_size": alignment_size,  # the loader's larger frames, where the poses were matched / aligned
        "refinement_scale": getattr(model.config, "refinement_scale", None) if refining else None,
        "undistorted": None if undistorted <= {None} else (undistorted - {None}) == {True},
        "limit": limit,
        "clips": n,
        "sparsification": (f"per image, {protocol.steps} steps removing {100 / protocol.steps:g} % of the pixels "
                           "each, most uncertain first (mono-uncertainty's compute_aucs); oracle ranks by the true "
                           "error; random = expected (flat) curve; AUSE = area(curve) - area(oracle), "
                           "AURG = full metric - area(curve); trapezoid over the fraction removed with 0 at 1"),
        "sparsification_input": "the scale-aligned, clamped prediction on the evaluated pixels",
        "filtered": f"the seven metrics on the X % most certain pixels of each image by {results['filtered_by']}",
        "regions_definition": "dynamic = moving-object mask, static = its complement, all = both, on evaluated pixels",
        "poses": ("per non-key frame, motion from the keyframe g_j inv(g_0): rotation angle of R_gt^T R_pred (deg), "
                  "angle between translations (deg), |t_gt - s t_pred| (m) with one least-squares s per clip"),
    })
    if run_info:
        proto.update(run_info)
    results = {"protocol": proto, **results,
               "model": model_info if model_info is not None else model_description(model)}
    results = json_ready(results)

    if out_dir is not None:
        with atomic_directory(out_dir, overwrite=overwrite) as tmp:
            atomic_write_text(Path(tmp) / "metrics.json", json.dumps(results, indent=2) + "\n")
            if report:
                from .report import write_report

                write_report(tmp, results, shown)
    return results
