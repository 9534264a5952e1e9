#!/usr/bin/env python3
"""PyTorch (Hugging Face transformers, sdpa attention) side of `salon bench dinov2`: one
forward pass of random-weight DINOv2 on the CPU, float32, 2 threads, for ViT-S/14 and
ViT-B/14, with and without 4 registers, at 224 × 224 and 686 × 364.

Prints one JSON object per line with the same keys as `salon bench dinov2 --json`
(`model`, `input`, `precision`, `ms_median`, `ms_min`, ...), so the two can be joined.

Run:  python3 tools/bench/dinov2_torch.py [--repeats 5] [--threads 2] [--only ViT-S/14]
      (needs torch and transformers; tested with torch 2.15.0, transformers 5.27.1)
"""
import argparse
import json
import statistics
import time

import torch
from transformers import Dinov2Config, Dinov2Model, Dinov2WithRegistersConfig, Dinov2WithRegistersModel

MODELS = [("ViT-S/14", 384, 6), ("ViT-B/14", 768, 12)]
INPUTS = [(224, 224), (686, 364)]


def build(dim, heads, registers):
    common = dict(hidden_size=dim, num_hidden_layers=12, num_attention_heads=heads, mlp_ratio=4,
                  image_size=518, patch_size=14, attn_implementation="sdpa")
    if registers:
        return Dinov2WithRegistersModel(Dinov2WithRegistersConfig(num_register_tokens=registers, **common)).eval()
    return Dinov2Model(Dinov2Config(**common)).eval()


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--only", default=None, help="one model name, e.g. ViT-S/14")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    for name, dim, heads in MODELS:
        if args.only and args.only != name:
            continue
        for registers in (0, 4):
            model = build(dim, heads, registers)
            for w, h in INPUTS:
                x = torch.rand(1, 3, h, w)
                times = []
                with torch.inference_mode():
                    model(pixel_values=x)  # warm-up, not counted
                    for _ in range(args.repeats):
                        t = time.perf_counter()
                        model(pixel_values=x)
                        times.append((time.perf_counter() - t) * 1e3)
                print(json.dumps({
                    "impl": f"pytorch {torch.__version__}",
                    "model": name,
                    "registers": registers,
                    "input": f"{w}x{h}",
                    "tokens": 1 + registers + (w // 14) * (h // 14),
                    "precision": "f32",
                    "threads": torch.get_num_threads(),
                    "ms_median": round(statistics.median(times), 2),
                    "ms_min": round(min(times), 2),
                    "repeats": args.repeats,
                }), flush=True)


if __name__ == "__main__":
    main()
