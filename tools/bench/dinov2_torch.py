#!/usr/bin/env python3
"""PyTorch (Hugging Face transformers) side of `salon bench dinov2`: one forward pass of
random-weight ViT-S/14 at 224 × 224 and ViT-B/14 at 686 × 364 on the CPU, 2 threads.

Run:  python3 tools/bench/dinov2_torch.py   (needs torch and transformers)
"""
import time

import torch
from transformers import Dinov2Config, Dinov2Model

torch.set_num_threads(2)
torch.manual_seed(0)
print(f"torch {torch.__version__}, threads {torch.get_num_threads()}\n")
print("| model | input | first pass | best of 3 |")
print("|---|---|---|---|")
for name, dim, heads, w, h in [("ViT-S/14", 384, 6, 224, 224), ("ViT-B/14", 768, 12, 686, 364)]:
    cfg = Dinov2Config(hidden_size=dim, num_hidden_layers=12, num_attention_heads=heads, mlp_ratio=4, image_size=518, patch_size=14)
    model = Dinov2Model(cfg).eval()
    x = torch.zeros(1, 3, h, w)
    with torch.inference_mode():
        t = time.perf_counter()
        model(pixel_values=x)
        first = time.perf_counter() - t
        best = float("inf")
        for _ in range(3):
            t = time.perf_counter()
            model(pixel_values=x)
            best = min(best, time.perf_counter() - t)
    print(f"| {name} (random weights) | {w}×{h} | {first * 1e3:.0f} ms | {best * 1e3:.0f} ms |")
