"""TorchRL transforms that run a frozen LaVA-Man backbone on env observations.

``LavaManTransform(model)`` appended to any TorchRL env (``TransformedEnv(env, LavaManTransform(m))``)
reads the image ``("observation", "image")`` uint8 ``[*B, 3, H, W]`` and the instruction
``"language_instruction"``, runs text → start encoder → fusion (``encoder_fusion``: the decoder is
dropped, paper appendix "Franka Kitchen") without gradients, and writes the pooled fused tokens as
``("lavaman", "embedding")`` float32 ``[*B, E]`` with ``E = model.config.width``. It plays the role of
TorchRL's ``R3MTransform`` / ``VIPTransform``.

Image size: by default the images reach the backbone as they come (its sin-cos position grid is
interpolated to any size divisible by the patch size). ``image_size=(H, W)`` resizes them first
(bilinear, antialiased, :func:`lavaman_rl.images.resize_uint8`), e.g. to the size the backbone was
pretrained at (``model.config.image_size``) when an env renders another size.

Pooling: ``"mean"`` averages the fused image tokens over the N patches (the image tokens after
bi-directional fusion carry the language conditioning); ``"mean_max"`` concatenates the mean and
the max over patches (``E = 2 × width``).

``ResizeImage(h, w)`` resizes env images ``[*B, C, H, W]`` to ``[*B, C, h, w]`` (bilinear, antialiased)
and updates the observation spec, in place of TorchRL's ``Resize``, which needs torchvision: uint8
images through :func:`lavaman_rl.images.resize_uint8`, floating ones (e.g. after ``ToTensorImage``)
through ``torch.nn.functional.interpolate``.
"""

from __future__ import annotations

import operator

import torch
import torch.nn.functional as F
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Composite, Unbounded
from torchrl.data.tensor_specs import ContinuousBox
from torchrl.envs.transforms import ObservationTransform, Transform

from lavaman_rl import keys
from lavaman_rl.images import resize_uint8
from lavaman_rl.modules import encoder_fusion
from lavaman_rl.instructions import instructions_of

__all__ = ["LavaManTransform", "POOLS", "ResizeImage", "pool_tokens"]

POOLS = ("mean", "mean_max")


def pool_tokens(tokens: torch.Tensor, pool: str = "mean") -> torch.Tensor:
    """``[B, N, D]`` fused tokens → ``[B, E]`` (``mean``: E = D; ``mean_max``: E = 2D)."""
    if pool == "mean":
        return tokens.mean(dim=1)
    if pool == "mean_max":
        return torch.cat([tokens.mean(dim=1), tokens.amax(dim=1)], dim=-1)
    raise ValueError(f"pool: expected one of {POOLS}, got {pool!r}")


class LavaManTransform(Transform):
    """Frozen LaVA-Man features for policies.

    Args:
        model: a ``LavaMan`` (from ``make_lavaman`` / ``load_lavaman``); its encoder and fusion are
            frozen (``requires_grad=False``) and kept in eval mode.
        in_keys: ``[image_key]`` (default ``[("observation", "image")]``).
        out_keys: ``[embedding_key]`` (default ``[("lavaman", "embedding")]``).
        pool: ``"mean"`` or ``"mean_max"`` over the fused patch tokens.
        batch_size: images per backbone call (bounds memory when transforming a whole dataset).
        del_image: drop the image from the output (saves memory in replay buffers).
        image_size: ``(H, W)`` the images are resized to before the backbone; None (default): as they
            come.
    """

    def __init__(self, model, in_keys=None, out_keys=None, pool: str = "mean",
                 batch_size: int = 64, del_image: bool = False, image_size: tuple[int, int] | None = None):
        in_keys = [keys.OBS_IMAGE] if in_keys is None else list(in_keys)
        out_keys = [keys.EMBEDDING] if out_keys is None else list(out_keys)
        if len(in_keys) != 1 or len(out_keys) != 1:
            raise ValueError(f"in_keys/out_keys: expected one image key and one output key, got {in_keys}, {out_keys}")
        if pool not in POOLS:
            raise ValueError(f"pool: expected one of {POOLS}, got {pool!r}")
        super().__init__(in_keys=in_keys, out_keys=out_keys)
        self.backbone = encoder_fusion(model)
        for p in self.backbone.parameters():
            p.requires_grad_(False)
        self.backbone.eval()
        self.pool = pool
        self.batch_size = int(batch_size)
        self.del_image = bool(del_image)
        if image_size is not None:
            image_size = tuple(int(v) for v in image_size)
            patch = int(model.config.patch_size)
            if len(image_size) != 2 or min(image_size) < patch or any(v % patch for v in image_size):
                raise ValueError(f"image_size: expected (H, W), both positive multiples of the patch size {patch}, "
                                 f"got {image_size}")
        self.image_size = image_size
        width = int(model.config.width)
        self.embedding_dim = width * (2 if pool == "mean_max" else 1)

    def train(self, mode: bool = True):  # the backbone stays frozen in eval mode
        super().train(mode)
        self.backbone.eval()
        return self

    @torch.no_grad()
    def embed(self, images: torch.Tensor, instructions: list[str]) -> torch.Tensor:
        """uint8 ``[B, 3, H, W]`` + B strings → float32 ``[B, E]`` (images resized to ``image_size`` if set)."""
        if images.dtype != torch.uint8 or images.dim() != 4 or images.shape[1] != 3:
            raise ValueError(f"images: expected uint8 [B, 3, H, W], got {images.dtype} {list(images.shape)}")
        if len(instructions) != images.shape[0]:
            raise ValueError(f"instructions: expected {images.shape[0]} strings, got {len(instructions)}")
        out = []
        for i in range(0, images.shape[0], self.batch_size):
            img = resize_uint8(images[i : i + self.batch_size], self.image_size)
            td = TensorDict({keys.OBS_IMAGE: img, keys.INSTRUCTION: instructions[i : i + self.batch_size]},
                            batch_size=[img.shape[0]])
            fused = self.backbone(td).get(keys.FUSED)
            out.append(pool_tokens(fused, self.pool).float())
        if not out:
            return torch.zeros(0, self.embedding_dim)
        return torch.cat(out)

    def _apply_transform(self, obs: torch.Tensor) -> torch.Tensor:  # pragma: no cover - unused
        raise RuntimeError("LavaManTransform needs the instruction too; it overrides _call")

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        in_key, out_key = self.in_keys[0], self.out_keys[0]
        if in_key not in next_tensordict.keys(include_nested=True):
            return next_tensordict
        images = next_tensordict.get(in_key)
        batch = images.shape[:-3]
        flat = images.reshape(-1, *images.shape[-3:])
        flat_td = next_tensordict.reshape(-1) if next_tensordict.batch_dims else next_tensordict.unsqueeze(0)
        instructions = instructions_of(flat_td)
        emb = self.embed(flat, instructions).to(images.device)
        next_tensordict.set(out_key, emb.reshape(*batch, self.embedding_dim))
        if self.del_image:
            next_tensordict.exclude(in_key, inplace=True)
        return next_tensordict

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Transforms a tensordict of any batch shape (e.g. a whole demo dataset ``[T]``)."""
        return self._call(tensordict)

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        return self._call(tensordict_reset)

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        in_key, out_key = self.in_keys[0], self.out_keys[0]
        if in_key not in observation_spec.keys(include_nested=True):
            raise KeyError(f"LavaManTransform: the env's observation spec has no image key {in_key!r}")
        spec = observation_spec[in_key]
        observation_spec[out_key] = Unbounded(
            shape=(*spec.shape[:-3], self.embedding_dim), dtype=torch.float32, device=spec.device
        )
        if self.del_image:
            del observation_spec[in_key]
        return observation_spec


def _pixels(name: str, value) -> int:
    """A positive int size argument, or a ValueError naming ``name``."""
    try:
        n = None if isinstance(value, bool) else operator.index(value)
    except TypeError:
        n = None
    if n is None or n < 1:
        raise ValueError(f"{name}: expected a positive int (pixels), got {value!r}")
    return int(n)


class ResizeImage(ObservationTransform):
    """Resizes images ``[*B, C, H, W]`` to ``[*B, C, h, w]``: bilinear, antialiased, no torchvision.

    uint8 images go through :func:`lavaman_rl.images.resize_uint8` (rounded, stay uint8); floating
    images through ``F.interpolate(mode="bilinear", antialias=True)`` in float32, returned in their own
    dtype. The observation spec of every ``out_key`` gets the new shape; a bounded spec keeps per-channel
    bounds (the min of ``low`` and the max of ``high`` over the image: a bilinear resize averages
    pixels with non-negative weights, so it never leaves them).

    Args:
        h, w: the output height and width in pixels (positive ints).
        in_keys: image keys (default ``[("observation", "image")]``).
        out_keys: where the resized images go (default: ``in_keys``, replacing them).

    ``TransformedEnv(env, ResizeImage(112, 56))``; also works as a module on a TensorDict of any batch
    shape (``ResizeImage(...)(td)``, e.g. in a replay buffer).
    """

    def __init__(self, h: int, w: int, in_keys=None, out_keys=None):
        self.size = (_pixels("h", h), _pixels("w", w))
        in_keys = [keys.OBS_IMAGE] if in_keys is None else list(in_keys)
        out_keys = list(in_keys) if out_keys is None else list(out_keys)
        if not in_keys or len(in_keys) != len(out_keys):
            raise ValueError(f"in_keys/out_keys: expected as many output keys as image keys (at least one), "
                             f"got {in_keys}, {out_keys}")
        super().__init__(in_keys=in_keys, out_keys=out_keys)

    def _apply_transform(self, images: torch.Tensor) -> torch.Tensor:
        """``[*B, C, H, W]`` → ``[*B, C, h, w]``, the same dtype."""
        if not isinstance(images, torch.Tensor) or images.dim() < 3:
            raise ValueError(f"{self.in_keys}: expected images [*B, C, H, W], got "
                             f"{list(images.shape) if isinstance(images, torch.Tensor) else type(images).__name__}")
        if images.dtype == torch.uint8:
            return resize_uint8(images, self.size)
        if not images.is_floating_point():
            raise TypeError(f"{self.in_keys}: expected uint8 or floating images, got {images.dtype}")
        if tuple(images.shape[-2:]) == self.size:
            return images
        x = images.reshape(-1, *images.shape[-3:]).float()
        x = F.interpolate(x, size=self.size, mode="bilinear", align_corners=False, antialias=True)
        return x.to(images.dtype).reshape(*images.shape[:-2], *self.size)

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        tolerant = self.missing_tolerance  # a partial reset may carry no image
        self.set_missing_tolerance(True)
        try:
            return self._call(tensordict_reset)
        finally:
            self.set_missing_tolerance(tolerant)

    def _resize_spec(self, spec, key):
        if len(spec.shape) < 3:
            raise ValueError(f"ResizeImage: {key!r} is not an image spec [*B, C, H, W]: shape {list(spec.shape)}")
        spec = spec.clone()
        shape = torch.Size([*spec.shape[:-2], *self.size])
        space = getattr(spec, "space", None)
        if isinstance(space, ContinuousBox):
            space.low = space.low.amin(dim=(-2, -1), keepdim=True).expand(shape).clone()
            space.high = space.high.amax(dim=(-2, -1), keepdim=True).expand(shape).clone()
        spec.shape = shape
        return spec

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        for in_key, out_key in zip(self.in_keys, self.out_keys):
            if in_key not in observation_spec.keys(include_nested=True):
                raise KeyError(f"ResizeImage: the env's observation spec has no image key {in_key!r}")
            observation_spec[out_key] = self._resize_spec(observation_spec[in_key], in_key)
        return observation_spec

    def __repr__(self) -> str:
        return f"{type(self).__name__}(h={self.size[0]}, w={self.size[1]}, in_keys={self.in_keys}, out_keys={self.out_keys})"
