"""Are the sample models any good? Validation MSE per mode against constant predictions.

For each model: the paper's validation loss (MSE of the 10th steer and 10th motor) per
behavioral mode on the model's own validation split, next to two constant predictions fitted on
the training split (the overall mean, and each mode's mean), and the correlation of the
predicted 10th steer and motor with the truth. `--plot FILE.png` draws the predicted and true
10th steer and motor along each validation segment.

    python benchmarks/sample_quality.py sample_data --models multinet-sample mtl-sample
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from multinet.checkpoints import list_models, load_predictor
from multinet.evaluate import MOTOR_10, STEER_10
from multinet.modes import BEHAVIORAL_NAMES
from multinet.moments import MomentConfig, MomentDataset
from multinet.runs import list_runs

IDX = [STEER_10, MOTOR_10]


@torch.inference_mode()
def predictions(info, ds: MomentDataset, batch: int = 128) -> np.ndarray:  # noqa: ANN001
    predict = load_predictor(info)
    out = [predict(b["images"], b["mode_index"]).numpy()
           for b in (ds.batch(list(range(i, min(i + batch, len(ds)))))
                     for i in range(0, len(ds), batch))]
    return np.concatenate(out)  # (N, 20)


def mse(a: np.ndarray, b: np.ndarray) -> float:
    return float(((a - b) ** 2).mean())


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("workspace", type=Path)
    p.add_argument("--models", nargs="+", required=True)
    p.add_argument("--plot", type=Path, default=None)
    args = p.parse_args()
    torch.set_num_threads(2)
    models = {m.name: m for m in list_models(args.workspace / "models")}
    runs = list_runs(args.workspace / "runs")
    plots = []
    for name in args.models:
        info = models[name]
        moments = MomentConfig(**info.meta.get("train_config", {}).get("moments", {}))
        train = MomentDataset(runs, moments, split="train")
        val = MomentDataset(runs, moments, split="val")
        t_train = train.targets(np.arange(len(train)))[:, IDX]  # (N, 2)
        t_val = val.targets(np.arange(len(val)))[:, IDX]  # (M, 2)
        pred = predictions(info, val)[:, IDX]  # (M, 2)
        print(f"\n{name} ({info.kind}), {len(val)} validation moments")
        print(f"{'mode':8s} {'model':>9s} {'const':>9s} {'mode const':>10s} {'corr steer':>10s} "
              f"{'corr motor':>10s}")
        overall = t_train.mean(0)
        for m, mode in enumerate(BEHAVIORAL_NAMES):
            sel = val.behavioral == m
            per_mode = t_train[train.behavioral == m].mean(0)
            corr = [np.corrcoef(pred[sel, k], t_val[sel, k])[0, 1] for k in range(2)]
            print(f"{mode:8s} {mse(pred[sel], t_val[sel]):9.5f} {mse(overall, t_val[sel]):9.5f} "
                  f"{mse(per_mode, t_val[sel]):10.5f} {corr[0]:10.3f} {corr[1]:10.3f}")
        print(f"{'overall':8s} {mse(pred, t_val):9.5f} {mse(overall, t_val):9.5f}")
        plots.append((name, val, pred, t_val))
    if args.plot:
        draw(plots, args.plot)


def draw(plots: list, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2 * len(plots), 1, figsize=(14, 3.2 * 2 * len(plots)), dpi=80)
    for k, (name, val, pred, truth) in enumerate(plots):
        for j, what in enumerate(("10th steer", "10th motor")):
            ax = axes[2 * k + j]
            x = np.arange(len(truth))
            ax.plot(x, truth[:, j], color="black", lw=1, label="truth")
            ax.plot(x, pred[:, j], color="tab:red", lw=1, label=name)
            for b in np.flatnonzero(np.diff(val.run_index)) + 0.5:
                ax.axvline(b, color="gray", lw=0.5)
            ax.set_title(f"{name}: {what} along the validation segments")
            ax.legend(loc="upper right")
    fig.tight_layout()
    fig.savefig(path)


if __name__ == "__main__":
    main()
