"""Validation during training: depth metrics and AUSE on a held-out split."""

from __future__ import annotations

import torch

from ..data.clip import collate


@torch.no_grad()
def validate(model, dataset, batch_size: int = 4, precision: str = "fp32") -> dict[str, float]:
    """Median-scaled depth metrics and the AUSE (abs rel) of sigma and entropy on ``dataset``.

    The ground truth is the dense map when clips carry one (``depth_dense``), else ``depth``; a
    data set without any depth ground truth gives an empty dict.

    The protocol is the SynthDrive one of :mod:`deepv2cd.eval` (per-image median scaling, depth
    capped to the model's range); it is the same code that ``deepv2cd eval`` runs.
    """
    from ..eval import align_prediction, depth_metrics, evaluation_mask, sparsification

    was_training = model.training
    model.eval()
    preds, sigmas, entropies, gts = [], [], [], []
    for start in range(0, len(dataset), batch_size):
        batch = collate([dataset[i] for i in range(start, min(start + batch_size, len(dataset)))])
        dev = next(model.parameters()).device
        # the networks' own poses: validation follows what training changes (and stays comparable)
        pred = model.predict(batch.images.to(dev), batch.intrinsics.to(dev), precision=precision,
                             pose_source="network")
        preds.append(pred.depth.cpu())
        entropies.append(pred.entropy.cpu())
        sigmas.append(None if pred.sigma is None else pred.sigma.cpu())
        # dense ground truth where the data set has it (a lidar-supervised stage is still judged
        # on every pixel), else the supervision itself
        gts.append(batch.depth if batch.depth_dense is None else batch.depth_dense)
    model.train(was_training)
    pred = torch.cat(preds)
    gt = torch.nan_to_num(torch.cat(gts), nan=0.0)
    if not bool((gt > 0).any()):
        return {}  # no depth ground truth to validate against
    cfg = model.config
    metrics = depth_metrics(pred, gt, scaling="median", min_depth=cfg.min_depth, max_depth=cfg.max_depth)
    out = {k: float(v) for k, v in metrics.items()}
    valid = evaluation_mask(gt, None, cfg.min_depth, cfg.max_depth)
    aligned, _ = align_prediction(pred, gt, valid, "median", cfg.min_depth, cfg.max_depth)
    out["ause_entropy"] = float(sparsification(aligned, gt, torch.cat(entropies), mask=valid)["abs_rel"]["ause"])
    if sigmas[0] is not None:
        out["ause_sigma"] = float(sparsification(aligned, gt, torch.cat(sigmas), mask=valid)["abs_rel"]["ause"])
    return out
