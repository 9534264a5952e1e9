#!/usr/bin/env python3
"""Tiny random DINOv2 models and their outputs, for salon-vision's parity test.

Run from the repository root:  python3 tools/golden/make_dinov2_fixture.py
Writes tests/fixtures/dinov2/{plain,registers}/{model.safetensors,config.json,outputs.json},
and tests/fixtures/dinov2/full_size/{model.safetensors,config.json,outputs.safetensors}: a narrow
model (width 32, 2 heads, 2 blocks, 4 registers, the 37 × 37 position table of 518-pixel
training) at the real input, 686 × 364 (1 274 patches), so that attention blocking, row tiling
and threading are checked at the token count that matters. Its pixels come from a formula that
the Rust test computes too (3 MB of pixels would otherwise be committed).
The Rust test (crates/salon-vision/tests/dinov2_parity.rs) loads the weights and matches every
hidden state, the final output and the value facet within 1e-4.
"""
import json
import os
import sys

import torch
import transformers
from safetensors.torch import save_file
from transformers import Dinov2Config, Dinov2Model, Dinov2WithRegistersConfig, Dinov2WithRegistersModel

OUT = os.path.join("tests", "fixtures", "dinov2")


def build(kind):
    common = dict(hidden_size=32, num_hidden_layers=3, num_attention_heads=4, mlp_ratio=4, image_size=70, patch_size=14,
                  layer_norm_eps=1e-6, hidden_act="gelu", layerscale_value=1.0)
    torch.manual_seed(0 if kind == "plain" else 1)
    if kind == "plain":
        model = Dinov2Model(Dinov2Config(**common))
    else:
        model = Dinov2WithRegistersModel(Dinov2WithRegistersConfig(num_register_tokens=4, **common))
    # Random, non-trivial values everywhere (the default init leaves layer scales at 1 and biases at 0).
    with torch.no_grad():
        for name, p in model.named_parameters():
            p.copy_(torch.randn_like(p) * (0.5 if p.dim() == 1 else 0.2))
    return model.eval()


def full_size_pixels(height, width):
    """pixel[c, y, x] = 0.5 + 0.4 sin(0.031 x (c + 1) + 0.017 y) cos(0.023 y - 0.5 c), in float64, then float32."""
    c = torch.arange(3, dtype=torch.float64).view(3, 1, 1)
    y = torch.arange(height, dtype=torch.float64).view(1, height, 1)
    x = torch.arange(width, dtype=torch.float64).view(1, 1, width)
    p = 0.5 + 0.4 * torch.sin(0.031 * x * (c + 1) + 0.017 * y) * torch.cos(0.023 * y - 0.5 * c)
    return p.to(torch.float32).unsqueeze(0)


def full_size():
    common = dict(hidden_size=32, num_hidden_layers=2, num_attention_heads=2, mlp_ratio=4, image_size=518, patch_size=14,
                  layer_norm_eps=1e-6, hidden_act="gelu", layerscale_value=1.0)
    torch.manual_seed(2)
    model = Dinov2WithRegistersModel(Dinov2WithRegistersConfig(num_register_tokens=4, **common))
    with torch.no_grad():
        for name, p in model.named_parameters():
            p.copy_(torch.randn_like(p) * (0.5 if p.dim() == 1 else 0.2))
    model = model.eval()
    d = os.path.join(OUT, "full_size")
    os.makedirs(d, exist_ok=True)
    model.save_pretrained(d, safe_serialization=True)
    pixels = full_size_pixels(364, 686)
    captured = {}
    hook = model.encoder.layer[1].attention.v_proj.register_forward_hook(lambda m, i, o: captured.setdefault("value", o))
    with torch.no_grad():
        out = model(pixel_values=pixels, output_hidden_states=True)
    hook.remove()
    tensors = {f"hidden_state_{i}": h[0].contiguous() for i, h in enumerate(out.hidden_states) if i > 0}
    tensors["last_hidden_state"] = out.last_hidden_state[0].contiguous()
    tensors["value_block_1"] = captured["value"][0].contiguous()
    save_file(tensors, os.path.join(d, "outputs.safetensors"),
              metadata={"torch": torch.__version__, "transformers": transformers.__version__,
                        "script": "tools/golden/make_dinov2_fixture.py"})
    print("wrote", d, sorted(os.listdir(d)))


def main():
    versions = {"python": sys.version.split()[0], "torch": torch.__version__, "transformers": transformers.__version__,
                "script": "tools/golden/make_dinov2_fixture.py"}
    for kind in ["plain", "registers"]:
        model = build(kind)
        d = os.path.join(OUT, kind)
        os.makedirs(d, exist_ok=True)
        model.save_pretrained(d, safe_serialization=True)
        torch.manual_seed(5)
        pixels = torch.randn(1, 3, 42, 56)   # 3 × 4 patches: not square, not the 5 × 5 of the position table
        captured = {}
        hook = model.encoder.layer[1].attention.v_proj.register_forward_hook(lambda m, i, o: captured.setdefault("value", o))
        with torch.no_grad():
            out = model(pixel_values=pixels, output_hidden_states=True)
        hook.remove()
        payload = {
            "versions": versions,
            "pixels": pixels.flatten().tolist(),
            "pixels_shape": list(pixels.shape),
            "hidden_states": [h[0].flatten().tolist() for h in out.hidden_states],
            "tokens": out.hidden_states[0].shape[1],
            "last_hidden_state": out.last_hidden_state[0].flatten().tolist(),
            "value_block_1": captured["value"][0].flatten().tolist(),
            "num_register_tokens": 4 if kind == "registers" else 0,
        }
        with open(os.path.join(d, "outputs.json"), "w") as f:
            json.dump(payload, f)
        print("wrote", d, sorted(os.listdir(d)))
    full_size()


if __name__ == "__main__":
    main()
