"""DeepV2cD: coupled inference of poses, keyframe depth and uncertainty (DESIGN.md section 4.4).

    Z^0 = constant (``init_depth``),  g^0 = pose initialisation network
    repeat ``iterations`` times:
        g^k = motion(I, Z^(k-1), g^(k-1))      (3 Flow-SE3 updates)
        Z^k, sigma^k, P^k = depth(I, g^k)

With ``config.photometric_refinement`` (an inference option, not the paper's), ``predict`` then refines
the last poses by direct photometric alignment through the final depth.

With ``uncertainty_head=False`` the model is DeepV2D. Public inputs and :class:`Prediction` are in
metres; the networks and :class:`ModelOutput` work in the internal unit ``metres * depth_scale``.
"""

from __future__ import annotations

import os
from typing import Any

import torch
from torch import nn

from .._checks import check_intrinsics, check_shape
from ..geometry import PhotometricRefinement, resize_intrinsics, se3_inverse
from .checkpoint import check_state, load_checkpoint, save_checkpoint
from .compiling import compile_networks
from .config import INFERENCE_SETTINGS, ModelConfig
from .depth import DepthNetwork
from .five_point import five_point_clip, keep_consistent
from .inputs import as_clip_images, as_intrinsics, as_poses, check_predict_options, resize_clip, resize_maps
from .motion import FlowOverride, MotionNetwork
from .outputs import DepthOutput, ModelOutput, MotionOutput, Prediction, scale_translation
from .precision import autocast, resolve_precision
from .refinement import align_poses, alignment_frames, extra_levels


class DeepV2cD(nn.Module):
    """The full model: a motion network and a depth network with the uncertainty head.

    Args:
        config: the :class:`ModelConfig` (default: the paper preset).

    Example:
        >>> model = DeepV2cD(ModelConfig.preset("cpu"))
        >>> images = torch.rand(3, 3, 64, 192) * 255           # N = 3 frames, keyframe first
        >>> pred = model.predict(images, [100.0, 100.0, 95.5, 31.5], iterations=1)
        >>> pred.depth.shape, pred.poses.shape
        (torch.Size([1, 64, 192]), torch.Size([1, 3, 4, 4]))
    """

    def __init__(self, config: ModelConfig | None = None) -> None:
        super().__init__()
        if config is None:
            config = ModelConfig.preset("paper")
        if not isinstance(config, ModelConfig):
            raise ValueError(f"config: expected a ModelConfig, got {type(config).__name__}")
        self.config = config
        self.motion = MotionNetwork(config)
        self.depth = DepthNetwork(config)
        self.training_record: dict[str, Any] = {}

    # --- units -------------------------------------------------------------------------------------
    def _depth_in(self, depth_m: torch.Tensor) -> torch.Tensor:
        return depth_m * self.config.depth_scale

    def _poses_in(self, poses_m: torch.Tensor) -> torch.Tensor:
        return scale_translation(poses_m, self.config.depth_scale)

    def _check_clip(self, images: torch.Tensor, intrinsics: torch.Tensor) -> None:
        check_shape("images", images, ["B", "N", 3, "H", "W"])
        B, N, _, H, W = images.shape
        if N < 2:
            raise ValueError(f"images: a clip needs at least 2 frames, got {N}")
        fixed_n = self.config.volume_mode == "concat" or self.config.pose_stack_frames
        if fixed_n and N != self.config.frames:
            raise ValueError(f"images: this model (volume_mode {self.config.volume_mode!r}, pose_stack_frames "
                             f"{self.config.pose_stack_frames}) takes exactly {self.config.frames} frames, got {N}")
        m = self.config.size_multiple
        if H % m or W % m:
            raise ValueError(
                f"images: the networks need sizes that are multiples of {m}, got {H} x {W} "
                f"(predict(..., resize=True) resizes to {self.config.height} x {self.config.width})"
            )
        check_intrinsics("intrinsics", intrinsics)
        check_shape("intrinsics", intrinsics, [B, 4])

    # --- training entry points --------------------------------------------------------------------
    def forward(
        self,
        images: torch.Tensor,
        intrinsics: torch.Tensor,
        iterations: int = 1,
        mode: str = "keyframe",
        depth_init: torch.Tensor | None = None,
        poses_init: torch.Tensor | None = None,
        depth_poses: torch.Tensor | None = None,
        pose_perturbation: torch.Tensor | None = None,
        precision: str = "fp32",
        intermediate: bool = True,
        refinement: PhotometricRefinement | None = None,
    ) -> ModelOutput:
        """Coupled motion/depth inference returning every intermediate output (for training).

        Args:
            images: ``[B, N, 3, H, W]`` float in [0, 255], keyframe first; H and W multiples of
                ``config.size_multiple``.
            intrinsics: ``[B, 4]`` for the images' size.
            iterations: motion/depth alternations (training usually uses 1, as DeepV2D).
            mode: ``"keyframe"`` or ``"global"`` (all pairs; runs the depth network once per frame).
            depth_init: ``[B, H, W]`` metres, the depth the first motion call sees (ground truth,
                filled ground truth or a cached prediction); default the constant ``init_depth``.
            poses_init: ``[B, N, 4, 4]`` metres, the first motion call's initial poses; default
                the pose-initialisation network.
            depth_poses: ``[B, N, 4, 4]`` metres, poses given to every depth-network call instead
                of the motion network's (ground-truth poses early in training).
            pose_perturbation: ``[B, N, 6]`` tangent noise ``g <- exp(delta) g`` on the first
                initial poses, translation part in the internal unit (DeepV2D's training delta).
            precision: ``"fp32"``, ``"bf16"`` (autocast; the geometry, the Gauss-Newton solve,
                softmax, soft-argmax, entropy and sigma stay in fp32/fp64) or ``"auto"``.
            intermediate: every depth head of every call and the motion residuals (training); False
                runs only the last head of each depth call, the uncertainty head and the entropy
                only in the last iteration and no residuals (inference reads nothing else).
            refinement: after the last iteration, refine the neighbours' poses photometrically
                through the final keyframe depth (:func:`refine_poses_photometric`); the refined
                poses are appended to the last :class:`MotionOutput`'s ``poses`` (so they are
                ``final_poses``). None: off (training).

        Returns:
            :class:`ModelOutput` (internal unit): ``.motion[k]`` holds the 1 + 3 pose sets,
            residual flows, confidences, targets and residuals of iteration k; ``.depth[k]`` the
            two heads' depths and logits, sigma, confidence and entropy; ``.depths`` and
            ``.pose_sets`` flatten them in order. The motion network sees a detached depth.
        """
        self._check_clip(images, intrinsics)
        if iterations < 1:
            raise ValueError(f"iterations: expected >= 1, got {iterations}")
        precision = resolve_precision(precision, images.device)
        with autocast(precision, images.device):
            return self._coupled(images, intrinsics, iterations, mode, depth_init, poses_init, depth_poses,
                                 pose_perturbation, intermediate, refinement)

    def _coupled(self, images, intrinsics, iterations, mode, depth_init, poses_init, depth_poses,
                 pose_perturbation, intermediate=True, refinement=None) -> ModelOutput:
        B, N, _, H, W = images.shape
        global_mode = mode == "global"
        if depth_init is None:
            depth = images.new_full((B, H, W), self.config.init_depth * self.config.depth_scale)
        else:
            check_shape("depth_init", depth_init, [B, H, W])
            depth = self._depth_in(depth_init.to(images.dtype))
        if global_mode:
            depth = depth[:, None].expand(B, N, H, W)
        poses = None
        if poses_init is not None:
            check_shape("poses_init", poses_init, [B, N, 4, 4])
            poses = self._poses_in(poses_init.to(images.dtype))
        fixed_poses = None
        if depth_poses is not None:
            check_shape("depth_poses", depth_poses, [B, N, 4, 4])
            fixed_poses = self._poses_in(depth_poses.to(images.dtype))

        # the image features of both networks do not depend on the iteration: once per clip
        motion_feats = self.motion.encode(images)
        depth_feats = self.depth.encode(images)
        out = ModelOutput(motion=[], depth=[], depth_scale=self.config.depth_scale)
        for it in range(iterations):
            m = self.motion(images, depth.detach(), intrinsics, poses, mode=mode,
                            perturbation=pose_perturbation if it == 0 else None, features=motion_feats,
                            residuals=intermediate)
            poses = m.final_poses
            d_poses = poses if fixed_poses is None else fixed_poses
            last = it + 1 == iterations
            # inference reads the uncertainty of the last iteration only (and no motion residuals)
            d = self.depth(images, d_poses, intrinsics, features=depth_feats, intermediate=intermediate,
                           uncertainty=intermediate or last)
            out.motion.append(m)
            out.depth.append(d)
            if not last:  # the next motion call's depth (every frame's in global mode)
                depth = (self._all_frame_depths(images, d_poses, intrinsics, d, depth_feats) if global_mode
                         else d.depth)
        if refinement is not None:  # the poses fitted to the pixels through the final depth
            m.poses.append(self._refine(images, d, poses, intrinsics, refinement))
        return out

    def _refine(self, images, d: DepthOutput, poses, intrinsics, refinement: PhotometricRefinement,
                levels_added: int = 0) -> torch.Tensor:
        """Photometrically refined poses through ``d``'s depth (weighed by its sigma, as configured),
        both resized to the images' size; ``intrinsics`` are for that size."""
        size = tuple(images.shape[-2:])
        sigma = d.sigma if self.config.sigma_weighted_refinement else None
        return align_poses(images, resize_maps(d.depth, size), resize_maps(sigma, size), poses, intrinsics,
                           refinement, levels_added)

    def _all_frame_depths(self, images, poses, intrinsics, key: DepthOutput, features) -> torch.Tensor:
        """``[B, N, H, W]``: the keyframe's depth and, for global mode, every other frame's."""
        N = images.shape[1]
        depths = [key.depth]
        for i in range(1, N):
            order = [i] + [k for k in range(N) if k != i]
            depths.append(self.depth(images[:, order], poses[:, order], intrinsics, features=features[:, order],
                                     intermediate=False, uncertainty=False).depth)
        return torch.stack(depths, dim=1)

    def motion_only(
        self,
        images: torch.Tensor,
        depth: torch.Tensor,
        poses_init: torch.Tensor | None,
        intrinsics: torch.Tensor,
        mode: str = "keyframe",
        pose_perturbation: torch.Tensor | None = None,
        flow_override: FlowOverride | None = None,
        precision: str = "fp32",
    ) -> ModelOutput:
        """One motion-network call given a depth (stage-1 training).

        Args:
            images: ``[B, N, 3, H, W]`` in [0, 255], keyframe first.
            depth: ``[B, H, W]`` keyframe depth in metres (``[B, N, H, W]`` in global mode).
            poses_init: ``[B, N, 4, 4]`` metres, or None for the pose-initialisation network.
            intrinsics: ``[B, 4]``.
            mode, pose_perturbation: as in :meth:`forward`.
            flow_override: replaces the residual-flow network (diagnostics, oracle tests).
            precision: as in :meth:`forward`.

        Returns:
            :class:`ModelOutput` with one :class:`MotionOutput` and no depth outputs.
        """
        self._check_clip(images, intrinsics)
        B, N, _, H, W = images.shape
        check_shape("depth", depth, [B, H, W] if depth.dim() == 3 else [B, N, H, W])
        poses = None if poses_init is None else self._poses_in(poses_init.to(images.dtype))
        with autocast(resolve_precision(precision, images.device), images.device):
            m = self.motion(images, self._depth_in(depth.to(images.dtype)), intrinsics, poses, mode=mode,
                            perturbation=pose_perturbation, flow_override=flow_override)
        return ModelOutput(motion=[m], depth=[], depth_scale=self.config.depth_scale)

    def depth_only(self, images: torch.Tensor, poses: torch.Tensor, intrinsics: torch.Tensor,
                   precision: str = "fp32") -> ModelOutput:
        """One depth-network call given poses (metres), e.g. ground truth; ``precision`` as in :meth:`forward`.

        Returns:
            :class:`ModelOutput` with one :class:`DepthOutput` and no motion outputs.
        """
        self._check_clip(images, intrinsics)
        check_shape("poses", poses, [images.shape[0], images.shape[1], 4, 4])
        with autocast(resolve_precision(precision, images.device), images.device):
            d = self.depth(images, self._poses_in(poses.to(images.dtype)), intrinsics)
        return ModelOutput(motion=[], depth=[d], depth_scale=self.config.depth_scale)

    # --- inference --------------------------------------------------------------------------------
    def predict(
        self,
        images: Any,
        intrinsics: Any,
        iterations: int | None = None,
        keyframe: int = 0,
        mode: str = "keyframe",
        resize: bool = True,
        precision: str = "auto",
        refine_poses: bool | None = None,
        poses: Any = None,
        alignment_images: Any = None,
        pose_source: str = "five-point",
    ) -> Prediction:
        """Poses, keyframe depth and uncertainty of a clip, in metres, under ``torch.inference_mode``.

        Images whose size differs from ``config.height x config.width`` are resized bilinearly
        (antialiased) to it, the intrinsics scaled to match (``resize_intrinsics``), and depth,
        sigma, confidence and entropy resized back bilinearly to the input size; poses are metric
        and need no change. With ``resize=False`` the networks run at the input size, which must
        then be a multiple of ``config.size_multiple``.

        Args:
            images: ``[B, N, 3, H, W]``, ``[N, 3, H, W]``, ``[N, H, W, 3]`` or a list of N frames;
                torch or numpy, uint8 or float in [0, 255]; N >= 2.
            intrinsics: ``[4]`` or ``[B, 4]`` = ``[fx, fy, cx, cy]`` in pixels of the input.
            iterations: motion/depth alternations (default ``config.iterations``, 5).
            keyframe: index of the keyframe among the N frames.
            mode: ``"keyframe"`` or ``"global"`` (all-pairs pose graph, slower).
            resize: resize to the config's size (True) or run at the input size.
            precision: ``"auto"`` (bf16 where the hardware runs it natively: CPUs with AMX or
                AVX512-BF16, CUDA GPUs of compute capability >= 8.0; fp32 elsewhere), ``"fp32"``
                or ``"bf16"``. The choice is ``Prediction.precision``.
            refine_poses: refine the last poses by direct photometric alignment through the final
                depth (:func:`deepv2cd.geometry.refine_poses_photometric`); None takes
                ``config.photometric_refinement`` (on in the shipped driving and indoor models).
                Frames larger than the network's size are aligned at up to
                ``config.refinement_scale`` times it (3 driving, 2 indoor), through the depth and
                sigma resized.
            poses: known world-to-camera poses of the frames in metres, ``[N, 4, 4]`` or
                ``[B, N, 4, 4]`` (GPS/IMU, lidar odometry, motion capture): the depth network runs
                once with them and the motion network and the refinement not at all; the depth
                is then metric. The poses returned are these, relative to the keyframe.
            alignment_images: the same N frames at another (larger) size, same view (a data
                loader's full frames): the five-point poses match them, and the refinement aligns
                them (at up to ``config.refinement_scale`` times the network's size) instead of
                ``images`` resized.
            pose_source: ``"five-point"`` (default): where SIFT matches and five-point RANSAC on
                the frames as given are reliable, their pose, scaled by the network's depth,
                replaces the motion network's before the refinement (:mod:`.five_point`; wide
                baselines, photos; rows in ``Prediction.five_point``). ``"network"``: its alone.

        Returns:
            :class:`Prediction`: ``depth``, ``sigma`` (metres, times ``config.sigma_calibration``),
            ``confidence``, ``entropy`` ``[B, H, W]`` and ``poses [B, N, 4, 4]`` (world-to-camera,
            metres, caller's frame order, keyframe identity).
        """
        clip = as_clip_images(images)
        B, N, _, H, W = clip.shape
        K = as_intrinsics(intrinsics, B)
        iterations = self.config.iterations if iterations is None else iterations
        check_predict_options(N, keyframe, iterations, mode, refine_poses, pose_source)
        known = None if poses is None else as_poses(poses, B, N)
        if known is not None and (refine_poses or mode == "global"):
            raise ValueError("poses: given poses are used as they are (no refine_poses, no global mode)")
        refine_poses = self.config.photometric_refinement if refine_poses is None else refine_poses
        refine_poses = refine_poses and known is None
        five_point = None

        order = [keyframe] + [i for i in range(N) if i != keyframe]
        device = next(self.parameters()).device
        precision = resolve_precision(precision, device)
        clip, K = clip[:, order].to(device), K.to(device)
        size, net_size = (H, W), (self.config.height, self.config.width)
        resized = resize and size != net_size
        net_clip, net_K = clip, K
        if resized:
            net_clip, net_K = resize_clip(clip, size, net_size), resize_intrinsics(K, size, net_size)

        was_training = self.training
        self.eval()
        try:
            with torch.inference_mode():
                if known is None:
                    out = self.forward(net_clip, net_K, iterations=iterations, mode=mode, precision=precision,
                                       intermediate=False)
                    d, final = out.depth[-1], out.final_poses
                    if pose_source == "five-point":  # matched on the largest frames at hand
                        match_clip, match_K = (clip, K) if alignment_images is None else alignment_frames(
                            clip, K, net_clip, None, resized, alignment_images, order)
                        final, five_point = five_point_clip(match_clip, match_K, d.depth, final,
                                                            self.config.depth_scale)
                        if any(r["used"] for rows in five_point for r in rows):  # the depth of these poses
                            d = self._final_depth(net_clip, final, net_K, precision)
                else:  # relative to the keyframe, as the networks' own
                    known = known[:, order].to(device)
                    final = self._poses_in((known @ se3_inverse(known[:, :1])).to(net_clip.dtype))
                    self._check_clip(net_clip, net_K)
                    d = self._final_depth(net_clip, final, net_K, precision)
                if refine_poses:  # through the final depth, at up to refinement_scale x the network's size
                    ref_clip, ref_K = alignment_frames(clip, K, net_clip, self.config.refinement_scale, resized,
                                                       alignment_images, order)
                    start = final
                    final = self._refine(ref_clip, d, final, ref_K, PhotometricRefinement(),
                                         extra_levels(tuple(ref_clip.shape[-2:]), net_size))
                    if five_point is not None:  # a refined pose must still fit the five-point matches
                        final = keep_consistent(final, start, five_point, self.config.depth_scale)
                    if self.config.depth_after_refinement:  # the depth of the poses returned
                        d = self._final_depth(net_clip, final, net_K, precision)
        finally:
            self.train(was_training)

        scale = self.config.depth_scale

        def back(x: torch.Tensor | None) -> torch.Tensor | None:
            return resize_maps(x, size) if resized else x

        poses_net = scale_translation(final, 1.0 / scale)
        poses = torch.empty_like(poses_net)
        poses[:, order] = poses_net  # back to the caller's frame order
        sigma = back(d.sigma)
        return Prediction(
            depth=back(d.depth / scale),
            sigma=None if sigma is None else sigma * (self.config.sigma_calibration / scale),
            confidence=back(d.confidence),
            entropy=back(d.entropy),
            poses=poses,
            keyframe=keyframe,
            precision=precision,
            five_point=None if five_point is None else [
                [{**{k: v for k, v in r.items() if k != "matches"}, "frame": order[r["frame"]]} for r in rows]
                for rows in five_point],
        )

    def _final_depth(self, images, poses, intrinsics, precision: str) -> DepthOutput:
        with autocast(precision, images.device):
            return self.depth(images, poses, intrinsics, intermediate=False, uncertainty=True)

    # --- compilation ------------------------------------------------------------------------------
    def compile_networks(self, dynamic: bool | None = False) -> DeepV2cD:
        """``torch.compile`` the convolutional parts in place (optional; see :func:`.compiling.compile_networks`)."""
        return compile_networks(self, dynamic)

    # --- checkpoints ------------------------------------------------------------------------------
    def save(self, path: str | os.PathLike, record: dict[str, Any] | None = None):
        """Write ``<path>.safetensors`` and ``<path>.json`` (config and the training ``record``).

        Returns:
            The two paths.
        """
        return save_checkpoint(path, self.config, self.state_dict(), record)

    def with_settings(self, **changes: Any) -> DeepV2cD:
        """The same weights and training record under other inference settings.

        Only ``INFERENCE_SETTINGS`` (``models.config``) may change (they shape no weight and no training step):
        ``model.with_settings(photometric_refinement=False)``.

        Raises:
            ValueError: a setting that is not an inference setting.
        """
        other_keys = sorted(set(changes) - set(INFERENCE_SETTINGS))
        if other_keys:
            raise ValueError(f"with_settings: {', '.join(other_keys)} shape the networks; only "
                             f"{', '.join(INFERENCE_SETTINGS)} may change")
        # normal tensors even when called under inference_mode, so the copy can be used anywhere
        with torch.inference_mode(False):
            other = DeepV2cD(self.config.replace(**changes)).to(next(self.parameters()).device)
            other.load_state_dict(self.state_dict())
        other.training_record = self.training_record
        return other.train(self.training)

    @classmethod
    def from_pretrained(cls, path: str | os.PathLike, device: str | torch.device = "cpu") -> DeepV2cD:
        """Load a checkpoint written by :meth:`save` (``path`` with or without a suffix).

        Raises:
            FileNotFoundError: a file is missing.
            ValueError: truncated or foreign files, or a config that does not match the weights.
        """
        config, state, record = load_checkpoint(path)
        model = cls(config)
        check_state(model.state_dict(), state, str(path))
        model.load_state_dict(state)
        model.training_record = record
        return model.to(device).eval()

    def num_parameters(self) -> dict[str, int]:
        """Trainable parameters per part: motion, depth (without the uncertainty head), uncertainty."""
        def count(m: nn.Module | None) -> int:
            return 0 if m is None else sum(p.numel() for p in m.parameters() if p.requires_grad)

        unc = count(self.depth.uncertainty)
        return {"motion": count(self.motion), "depth": count(self.depth) - unc, "uncertainty": unc,
                "total": count(self)}


__all__ = ["DeepV2cD", "ModelOutput", "MotionOutput", "DepthOutput", "Prediction"]

