"""Training iterations per second and inference seconds per 15-frame sequence, per config and size.

Makes its own small dataset (2 tabletop sequences per size), then for each config times
forward + loss + backward + AdamW step on one sequence of `train.frames` frames, and a no-grad
forward over all 15 frames of a sequence (what `stow track` runs). Median of --repeats runs after
one warm-up. Run:

    python benchmarks/model_speed.py [--configs configs/cpu-tabletop.yaml configs/paper-tabletop.yaml] [--repeats 3]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import torch

from stow.config import load_config
from stow.data.dataset import SequenceDataset, collate
from stow.sim.generate import GenerateConfig, generate
from stow.methods import architecture, build_network
from stow.train.loop import TrainingStep


def timed(fn, repeats: int) -> list[float]:
    fn()  # warm-up
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return times


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--configs", nargs="+", default=["configs/cpu-tabletop.yaml", "configs/paper-tabletop.yaml"])
    parser.add_argument("--sizes", nargs="+", default=["320x240", "640x480"])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--variant", action="append", default=[], metavar="OVERRIDES",
                        help="also time the first config with these space-separated key=value overrides "
                             "(repeatable), e.g. 'model.hidden_dim=256 model.num_queries=100'")
    args = parser.parse_args()
    runs = [(path, Path(path).stem, []) for path in args.configs]
    runs += [(args.configs[0], f"{Path(args.configs[0]).stem} + {v}", v.split()) for v in args.variant]
    torch.manual_seed(0)
    device = torch.device("cuda" if torch.cuda.is_available() else "cpu")
    print(f"# device: {device}, torch {torch.__version__}, {torch.get_num_threads()} threads; median of {args.repeats}")
    print("| config | params (M) | size | train frames | train it/s | inference s / 15 frames |")
    print("|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for size in args.sizes:
            width, height = (int(v) for v in size.split("x"))
            data = Path(tmp) / size
            generate(GenerateConfig(scene="tabletop", split="test", sequences=1, frames=15, width=width,
                                    height=height, seed=1), data, progress=False)
            all_frames = collate([SequenceDataset(data, 15, (width, height))[0]])["frames"].to(device)
            for path, name, overrides in runs:
                cfg = load_config(path, ["model.pretrained=false", *overrides])
                model = build_network(cfg.model).to(device)
                step = TrainingStep(model, architecture(cfg.model).criterion(cfg.loss)).to(device)
                optimizer = torch.optim.AdamW(step.parameters(), lr=1e-5)
                train_set = SequenceDataset(data, cfg.train.frames, (width, height), augment=True)
                batch = collate([train_set[0]])
                frames = batch["frames"].to(device)
                targets = [[{k: v.to(device) for k, v in f.items()} for f in s] for s in batch["targets"]]

                def train_step():
                    losses = step(frames, targets)
                    optimizer.zero_grad()
                    losses["total"].backward()
                    optimizer.step()

                @torch.no_grad()
                def inference():
                    model.eval()
                    model(all_frames)
                    model.train()

                train_s = statistics.median(timed(train_step, args.repeats))
                infer_s = statistics.median(timed(inference, args.repeats))
                params = sum(p.numel() for p in model.parameters()) / 1e6
                print(f"| {name} | {params:.1f} | {size} | {cfg.train.frames} | {1 / train_s:.2f} | {infer_s:.2f} |",
                      flush=True)


if __name__ == "__main__":
    main()
