#!/usr/bin/env python3
"""`salon bench dinov2` and `tools/bench/dinov2_torch.py` side by side, alternating per model
for several rounds (this kind of machine drifts by 10-20 % over minutes, so each ratio is taken
within one round), then one Markdown table: per setting, each side's median over rounds of its
per-round median, and the median of the per-round ratios salon / PyTorch.

Run:  python3 tools/bench/dinov2_side_by_side.py [--rounds 3] [--repeats 5]
          [--salon ./target/release/salon] [--python python3] [--jsonl out.jsonl]
          [--precision f32,int8]   (salon's number formats; PyTorch runs float32)
(salon built with `--features dinov2`; the Python needs torch and transformers.)
"""
import argparse
import json
import statistics
import subprocess
import sys

MODELS = ["ViT-S/14", "ViT-B/14"]


def run(cmd):
    out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
    return [json.loads(line) for line in out.splitlines() if line.startswith("{")]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--salon", default="./target/release/salon")
    ap.add_argument("--python", default=sys.executable)
    ap.add_argument("--jsonl", default=None, help="also write every measurement here")
    ap.add_argument("--precision", default="f32", help="salon's precisions, comma-separated (int8 needs AVX2, VNNI for full speed)")
    args = ap.parse_args()
    rows = []
    for r in range(args.rounds):
        for model in MODELS:
            for side, cmd in [
                ("salon", [args.salon, "bench", "dinov2", "--json", "--repeats", str(args.repeats), "--only", model,
                           "--precision", args.precision]),
                ("pytorch", [args.python, "tools/bench/dinov2_torch.py", "--repeats", str(args.repeats), "--only", model]),
            ]:
                for m in run(cmd):
                    m.update(side=side, round=r)
                    rows.append(m)
                    print(json.dumps(m), file=sys.stderr, flush=True)
    if args.jsonl:
        with open(args.jsonl, "w") as f:
            for m in rows:
                f.write(json.dumps(m) + "\n")
    key = lambda m: (m["model"], m["registers"], m["input"])
    settings = sorted({key(m) for m in rows}, key=lambda k: (MODELS.index(k[0]), k[1], k[2]))
    precisions = args.precision.split(",")
    features = {m["precision"]: m.get("cpu_features", "?") for m in rows if m["side"] == "salon"}
    print(f"rounds: {args.rounds}, repeats per round: {args.repeats}; "
          f"{rows[0]['threads']} threads; PyTorch float32; salon "
          + "; ".join(f"{p} on {features.get(p, '?')}" for p in precisions)
          + "; times are medians over rounds of per-round medians\n")
    print("| model | registers | input | tokens | salon precision | salon | PyTorch float32 | salon / PyTorch (median of rounds) | per round |")
    print("|---|---|---|---|---|---|---|---|---|")
    for k, precision in [(k, p) for k in settings for p in precisions]:
        per_round = []
        ours, theirs = [], []
        for r in range(args.rounds):
            a = [m for m in rows if key(m) == k and m["round"] == r and m["side"] == "salon" and m["precision"] == precision]
            b = [m for m in rows if key(m) == k and m["round"] == r and m["side"] == "pytorch"]
            if a and b:
                ours.append(a[0]["ms_median"])
                theirs.append(b[0]["ms_median"])
                per_round.append(a[0]["ms_median"] / b[0]["ms_median"])
        tokens = next(m["tokens"] for m in rows if key(m) == k)
        print(f"| {k[0]} | {k[1]} | {k[2].replace('x', ' × ')} | {tokens} | {precision} | {statistics.median(ours):.1f} ms | "
              f"{statistics.median(theirs):.1f} ms | **{statistics.median(per_round):.2f}×** | "
              f"{', '.join(f'{x:.2f}' for x in per_round)} |")


if __name__ == "__main__":
    main()
