"""Every TensorDict key the project uses, in one place (the model's keys are described in docs/model.md).

Nested keys are tuples. Images are uint8 ``[*B, 3, H, W]`` in storage and env outputs; modules
normalise internally.
"""

# observations (TorchRL VLA schema where it applies)
OBS_IMAGE = ("observation", "image")  # uint8 [*B, 3, H, W] current / start RGB
OBS_HEIGHT = ("observation", "height")  # float32 [*B, 1, H, W] top-down height map, metres
OBS_STATE = ("observation", "state")  # float32 [*B, S] proprioception
INSTRUCTION = "language_instruction"  # NonTensor str
GOAL_IMAGE = ("goal", "image")  # uint8 [*B, 3, H, W] goal RGB (pretraining pairs)

# model intermediates
TEXT_TOKENS = ("lavaman", "text_tokens")  # float [B, L, Dt]
TEXT_VALID = ("lavaman", "text_valid")  # bool [B, L], True = real token
START_TOKENS = ("lavaman", "start_tokens")  # float [B, N, D]
GOAL_TOKENS = ("lavaman", "goal_tokens")  # float [B, N, D] encoded visible goal patches (masked rows unused)
GOAL_HIDDEN = ("lavaman", "goal_hidden")  # bool [B, N], True = hidden
FUSED = ("lavaman", "fused")  # float [B, N, D]
FUSED_TEXT = ("lavaman", "fused_text")  # float [B, L, D]
DECODED = ("lavaman", "decoded")  # float [B, N, Dd]
GOAL_PRED = ("lavaman", "goal_pred")  # float [B, 3, H, W], normalised pixel space
GOAL_PATCH_PRED = ("lavaman", "goal_patch_pred")  # float [B, N, p*p*3]
LOSS = ("lavaman", "loss")  # float []

# actions: SE(2) poses (x, y, yaw) in the workspace frame
ACTION_PICK = ("action", "pick")  # float32 [*B, 3]
ACTION_PLACE = ("action", "place")  # float32 [*B, 3]
ACTION = "action"  # float32 [*B, A] continuous control (Franka Kitchen)

# affordance logits
AFFORD_PICK = ("affordance", "pick")  # float32 [B, H, W]
AFFORD_PLACE = ("affordance", "place")  # float32 [B, R, H, W]

# fine-tuning labels of a demonstration step (lavaman_rl.data.affordance_samples.AffordanceDemos)
LABEL_PICK = ("label", "pick")  # long [B, 2] (row, col) demonstrated pick pixel
LABEL_PLACE = ("label", "place")  # long [B, 2] (row, col) demonstrated place pixel
LABEL_ROT = ("label", "rot")  # long [B] rotation bin of place_yaw - pick_yaw
LABEL_GOAL_IMAGE = ("label", "goal_image")  # uint8 [B, 3, H, W] the observation after the step's action

# env bookkeeping (flat in _step output, under "next" in rollouts)
REWARD = "reward"
DONE = "done"
TERMINATED = "terminated"
TRUNCATED = "truncated"
SUCCESS = "success"
EMBEDDING = ("lavaman", "embedding")  # float [B, E] frozen feature for policies
AFFORD_PICK_PIX = ("affordance", "pick_pix")  # long [B, 2] (row, col) pick the place map is conditioned on
START_HIDDEN = ("lavaman", "start_hidden")  # bool [B, N], True = hidden (only the mask_start_ratio ablation)
START_CLS = ("lavaman", "start_cls")  # float [B, 1, D] encoded cls token of the start image (cls_token presets)
GOAL_CLS = ("lavaman", "goal_cls")  # float [B, 1, D] encoded cls token of the goal image (cls_token presets)
FUSED_CLS = ("lavaman", "fused_cls")  # float [B, 1, D] start cls token after fusion (cls_token presets)
AFFORD_PLACE_PIX = ("affordance", "place_pix")  # long [B, 2] (row, col) argmax of the place map
GROUNDING_BOX = ("grounding", "box")  # float32 [B, 4] target box, normalised (x1, y1, x2, y2)
GROUNDING_PRED = ("grounding", "pred")  # float32 [B, 4] predicted box, normalised (x1, y1, x2, y2)
GROUNDING_TOKEN_LOGITS = ("grounding", "token_logits")  # float32 [B, N] per-token score of holding the referred object's centre
GROUNDING_TOKEN_BOXES = ("grounding", "token_boxes")  # float32 [B, N, 4] each token's proposed box, normalised xyxy
GROUNDING_CLUTTER = ("grounding", "clutter")  # long [B] clutter level 0 Minimum, 1 Medium, 2 Maximum

# behaviour cloning with an observation history and action chunks (lavaman_rl.data.bc_samples)
HISTORY_EMBEDDING = ("history", "embedding")  # float [B, H * E] the last H embeddings, oldest first (CatFrames)
HISTORY_STATE = ("history", "state")  # float [B, H * S] the last H states, oldest first (CatFrames)
ACTION_CHUNK = "action_chunk"  # float [B, K * A] the actions of steps t ... t + K - 1 (the last repeated past the end)
ACTION_IS_PAD = "action_is_pad"  # bool [B, K] True where ACTION_CHUNK repeats the episode's last action
IS_INIT = "is_init"  # bool [*B, 1] True on an episode's first step (TorchRL's InitTracker)
