"""Synthetic affordance scenes shared by the head tests."""

import torch


def blocks(b: int, h: int, w: int, seed: int = 0):
    """``[h, w]`` images with a red square at the pick and a green square at the place (rotation label 0)."""
    H, W = h, w
    g = torch.Generator().manual_seed(seed)
    img = torch.zeros(b, 3, H, W, dtype=torch.uint8)
    hgt = torch.zeros(b, 1, H, W)
    pick = torch.stack([torch.randint(20, H - 20, (b,), generator=g), torch.randint(20, W - 20, (b,), generator=g)], -1)
    place = torch.stack([torch.randint(20, H - 20, (b,), generator=g), torch.randint(20, W - 20, (b,), generator=g)], -1)
    for i in range(b):
        r, c = pick[i].tolist()
        img[i, 0, r - 6 : r + 7, c - 6 : c + 7] = 255
        hgt[i, 0, r - 6 : r + 7, c - 6 : c + 7] = 0.04
        r, c = place[i].tolist()
        img[i, 1, r - 10 : r + 11, c - 10 : c + 11] = 255
    return img, hgt, pick, place
