"""LaVA-Man networks as TensorDictModules (see docs/model.md)."""

from .decoder import DecoderBlock, GoalDecoder, StartStreamBlock, StartStreamDecoder
from .fusion import BiAttentionBlock, BiAttentionFusion, BiFusionBlock, Fusion
from .heads.goal_image import CHANGE_THRESHOLD, GoalImageHead, changed_patches, patchify, unpatchify
from .lavaman import (
    PRESETS,
    LavaMan,
    LavaManConfig,
    build_lavaman,
    encoder_fusion,
    load_config,
    load_lavaman,
    make_config,
    make_lavaman,
    random_like,
    save_lavaman,
)
from .masking import GoalMasker, hidden_count, sample_mask
from .reference import ReferenceReport, load_reference_checkpoint, reference_manifest
from .pixels import denormalize, normalize
from .text import (
    CLIPTextEncoder,
    MiniLMTextEncoder,
    TextEncoder,
    TextEncoderNotFoundError,
    make_text_encoder,
)
from .vit import Block, PatchEmbed, SiameseViT, ViTEncoder, sincos_pos_embed

__all__ = [
    "Block", "BiFusionBlock", "CLIPTextEncoder", "DecoderBlock", "Fusion", "GoalDecoder", "GoalImageHead",
    "GoalMasker", "LavaMan", "LavaManConfig", "MiniLMTextEncoder", "PRESETS", "PatchEmbed", "SiameseViT",
    "TextEncoder", "TextEncoderNotFoundError", "ViTEncoder", "build_lavaman", "denormalize", "encoder_fusion",
    "hidden_count", "load_config", "load_lavaman", "make_config", "make_lavaman", "random_like",
    "CHANGE_THRESHOLD", "changed_patches", "make_text_encoder", "normalize", "patchify", "sample_mask", "save_lavaman", "sincos_pos_embed", "unpatchify",
    "BiAttentionBlock", "BiAttentionFusion", "ReferenceReport", "StartStreamBlock", "StartStreamDecoder",
    "load_reference_checkpoint", "reference_manifest",
]
