"""Synthetic affordance scenes shared by the head tests."""

import torch


def blocks(b: int, h: int, w: int, seed: int = 0, margin: int = 20, pick_half: int = 6, place_half: int = 10,
           pick_height: float = 0.04, generator: torch.Generator | None = None):
    """``b`` images ``[3, h, w]`` with a red square (half-size ``pick_half``, ``pick_height`` m tall) at the
    pick and a green square (``place_half``) at the place, both at least ``margin`` px from the border
    (rotation label 0): ``(img uint8 [b, 3, h, w], height [b, 1, h, w], pick [b, 2], place [b, 2])``.
    Drawn from ``generator`` (default: a new one seeded with ``seed``)."""
    g = generator if generator is not None else torch.Generator().manual_seed(seed)
    img = torch.zeros(b, 3, h, w, dtype=torch.uint8)
    hgt = torch.zeros(b, 1, h, w)
    pick = torch.stack([torch.randint(margin, h - margin, (b,), generator=g),
                        torch.randint(margin, w - margin, (b,), generator=g)], -1)
    place = torch.stack([torch.randint(margin, h - margin, (b,), generator=g),
                         torch.randint(margin, w - margin, (b,), generator=g)], -1)
    for i in range(b):
        r, c = pick[i].tolist()
        img[i, 0, r - pick_half : r + pick_half + 1, c - pick_half : c + pick_half + 1] = 255
        hgt[i, 0, r - pick_half : r + pick_half + 1, c - pick_half : c + pick_half + 1] = pick_height
        r, c = place[i].tolist()
        img[i, 1, r - place_half : r + place_half + 1, c - place_half : c + place_half + 1] = 255
    return img, hgt, pick, place
