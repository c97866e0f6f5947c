"""The trainer: epochs of mode-equalized batches, Adadelta, checkpoints, resume, progress events.

As in the paper: Adadelta with its defaults, gradient norm clipped to 1.0, training loss the MSE
over all 20 outputs, validation loss the MSE of the 10th steer and 10th motor, per behavioral mode
and overall, every epoch. MultiNet and the branched net train one network on every mode, in
batches that hold each mode equally often; MTL trains one network per mode on that mode's
moments only. Every network sees the same number of moments per epoch (`moments_per_epoch`), so
MultiNet and each MTL network are trained on the same number of moments.

Two knobs beyond the paper, for short trainings (the sample models): `lr`, Adadelta's learning
rate (the paper's 1.0 overshoots in the first hundred steps: its steps grow as E[dx^2] fills
and the output layer swings by many times the targets' range), and `output_init="mean"`, which
starts the output layer at the training targets' mean (see `start_outputs_at_mean`).

Beyond the paper, for learning per sample (docs/TRAINING.md, "The recipe"): `optimizer="adamw"`
with `schedule="cosine"` (linear warm-up over `warmup_fraction` of the steps, then cosine decay
to zero), and `target_scaling="zscore"` (the loss in per-output z units of the training split;
the net undoes it, `multinet.nets.Head`). Both are recorded in every checkpoint.

Resume: a state file (`models/<name>.state.pt`, plain tensors and numbers, loaded with
weights_only=True) is written atomically every `save_every_steps` steps and after each epoch.
The batches of an epoch are a pure function of (seed, epoch), so a run killed mid-epoch and
resumed skips the batches it had done and reaches the same state as an uninterrupted run.

Multi-GPU / multi-node: launch with `torchrun`; the trainer sees RANK/WORLD_SIZE, uses
DistributedDataParallel with a distributed mode-balanced sampler (nccl on CUDA, gloo on CPU),
and only rank 0 writes files and emits events.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Literal

import torch
from torch import nn

from multinet.checkpoints import CheckpointError, load_checkpoint, save_checkpoint, write_atomic
from multinet.checkpoints import read_meta as load_checkpoint_meta
from multinet.distributed import (
    DistEnv,
    all_reduce_sum,
    average_buffers,
    setup_distributed,
    teardown_distributed,
)
from multinet.evaluate import train_loss
from multinet.links import LinkError, refuse_link
from multinet.modes import BEHAVIORAL_NAMES
from multinet.moments import MomentConfig, MomentDataset
from multinet.nets import (
    Head,
    Kind,
    NetConfig,
    TargetScaling,
    build_net,
    count_parameters,
    mode_tensor,
    set_target_scaling,
    to_z,
)
from multinet.predict import ModeLosses, ModeMap, ModeMapError, squared_errors
from multinet.provenance import snapshot
from multinet.sampling import ModeBalancedBatchSampler

Event = dict
OnEvent = Callable[[Event], None]
STATE_FORMAT = "multinet-view train state v1"


class TrainError(ValueError):
    """A training request that cannot run as given (no data, a mode without moments, ...)."""


def check_epoch_size(moments_per_epoch: int | None, batch_size: int) -> None:
    """An epoch must hold at least one whole batch: fewer moments than the batch size would make
    an epoch of no steps, so the trainer refuses it (and the job API before queueing it)."""
    if moments_per_epoch is not None and moments_per_epoch < batch_size:
        raise ValueError(
            f"moments_per_epoch {moments_per_epoch} is below batch_size {batch_size}: an epoch "
            f"needs at least one whole batch"
        )


@dataclass(frozen=True)
class TrainConfig:
    """One training: which data, which kind of net, how long, where checkpoints go.

    `runs` are run files; `models_dir` receives `<name>.safetensors` (MTL: `<name>-<mode>...`)
    and the resume state. With `save=False` nothing is written (experiment trials).
    """

    runs: tuple[str, ...] = ()
    models_dir: str | None = None
    name: str | None = None  # default: the kind
    kind: Kind = "multinet"
    mode_names: tuple[str, ...] = BEHAVIORAL_NAMES
    moments: MomentConfig = field(default_factory=MomentConfig)
    epochs: int = 24
    batch_size: int = 64  # global: split across processes under torchrun
    moments_per_epoch: int | None = None  # None: the size of the training split
    seed: int = 0
    lr: float = 1.0  # Adadelta's defaults, as the paper used (the sample models use 0.1)
    rho: float = 0.9
    eps: float = 1e-6
    output_init: Literal["net", "mean"] = "net"  # mean: see start_outputs_at_mean
    optimizer: Literal["adadelta", "adamw"] = "adadelta"  # adadelta: the paper's
    schedule: Literal["constant", "cosine"] = "constant"  # cosine: warm-up, then cosine to 0
    warmup_fraction: float = 0.05  # of all steps, with schedule cosine
    weight_decay: float = 0.01  # AdamW's (decoupled); Adadelta has none, as the paper
    target_scaling: TargetScaling = "none"  # zscore: the loss in per-output z units
    clip_norm: float = 1.0
    device: str = "auto"  # auto: cuda when available, else cpu
    threads: int | None = None  # CPU threads; None: OMP_NUM_THREADS if set, else the cores
    num_workers: int = 0  # DataLoader workers; 0 is fastest on 2 cores (measured)
    amp: Literal["off", "bf16"] = "off"
    channels_last: bool = True
    val_batch_size: int = 256
    save: bool = True
    save_every_steps: int = 100  # resume granularity inside an epoch
    checkpoint_dtype: Literal["float32", "float16"] = "float32"
    # last: each epoch's checkpoint replaces the one before; best: a network's checkpoint is
    # replaced only when its validation loss (MTL: its own mode's) is the lowest so far, so a
    # net that starts to over-fit keeps its best epoch (the validation split then also chose it)
    keep: Literal["last", "best"] = "last"
    keep_state: bool = True  # False: delete the resume state once training completes
    resume: bool = True
    # fine-tuning (DAgger): checkpoint files the networks start from instead of a fresh init,
    # one per network (MultiNet/branched: one; MTL: one per mode, in mode_names order)
    init_from: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        for key in ("epochs", "batch_size", "save_every_steps", "val_batch_size"):
            if getattr(self, key) < 1:
                raise ValueError(f"{key} must be >= 1, got {getattr(self, key)}")
        if not self.lr > 0:
            raise ValueError(f"lr must be > 0, got {self.lr}")
        for key, allowed in (("optimizer", ("adadelta", "adamw")),
                             ("schedule", ("constant", "cosine")),
                             ("target_scaling", ("none", "zscore")),
                             ("keep", ("last", "best"))):
            if getattr(self, key) not in allowed:
                raise ValueError(f"{key} must be one of {', '.join(allowed)}, "
                                 f"got {getattr(self, key)!r}")
        if not 0.0 <= self.warmup_fraction < 1.0:
            raise ValueError(f"warmup_fraction must be in [0, 1), got {self.warmup_fraction}")
        if not self.weight_decay >= 0:
            raise ValueError(f"weight_decay must be >= 0, got {self.weight_decay}")
        if self.output_init not in ("net", "mean"):
            raise ValueError(f"output_init must be 'net' or 'mean', got {self.output_init!r}")
        check_epoch_size(self.moments_per_epoch, self.batch_size)
        if self.save and self.models_dir is None:
            raise ValueError("save=True needs models_dir (where checkpoints go)")
        object.__setattr__(self, "runs", tuple(str(r) for r in self.runs))
        object.__setattr__(self, "mode_names", tuple(self.mode_names))
        object.__setattr__(self, "init_from", tuple(str(p) for p in self.init_from))

    @property
    def run_name(self) -> str:
        return self.name or self.kind

    def to_dict(self) -> dict:
        d = asdict(self)
        d["runs"], d["mode_names"] = list(self.runs), list(self.mode_names)
        d["init_from"] = list(self.init_from)
        return json.loads(json.dumps(d, default=list))

    @classmethod
    def from_dict(cls, d: dict) -> TrainConfig:
        """The inverse of to_dict (for JSON configs, child processes and torchrun)."""
        known = {k: v for k, v in d.items() if k in cls.__dataclass_fields__}
        if isinstance(known.get("moments"), dict):
            known["moments"] = MomentConfig(**known["moments"])
        for key in ("runs", "mode_names", "init_from"):
            if key in known:
                known[key] = tuple(known[key])
        return cls(**known)

    def resume_key(self) -> dict:
        """The fields a resumed run must share with the one that wrote the state (not epochs)."""
        d = self.to_dict()
        for k in ("epochs", "device", "threads", "num_workers", "save_every_steps", "resume",
                  "keep_state", "val_batch_size", "checkpoint_dtype"):
            d.pop(k, None)
        for k in RECIPE_DEFAULTS:  # the paper's recipe keys states as before these fields
            if d.get(k) == RECIPE_DEFAULTS[k]:
                d.pop(k)
        return d


# the recipe fields and their defaults (the paper's): a state of the default recipe written
# before they existed still resumes
RECIPE_DEFAULTS = {"optimizer": "adadelta", "schedule": "constant", "warmup_fraction": 0.05,
                   "weight_decay": 0.01, "target_scaling": "none", "keep": "last"}


@dataclass
class Member:
    """One network being trained: MultiNet/branched have one, MTL one per behavioral mode."""

    label: str  # file stem
    mode: int | None  # MTL: the mode it is trained on; None: every mode
    net: nn.Module  # possibly wrapped in DistributedDataParallel
    optimizer: torch.optim.Optimizer
    indices: list[int]  # training moments it draws from

    @property
    def module(self) -> nn.Module:
        return getattr(self.net, "module", self.net)


@dataclass
class TrainResult:
    name: str
    kind: str
    paths: list[Path]
    history: list[dict]
    parameters: int
    resumed_from: tuple[int, int] | None  # (epoch, step) the run went on from, if resumed
    nets: list[nn.Module] = field(default_factory=list, repr=False)  # trained, unwrapped
    provenance: dict = field(default_factory=dict)  # multinet.provenance.snapshot it trained on


def choose_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


def configure_threads(device: torch.device, threads: int | None, local_world: int) -> None:
    """On CPU use the cores this process may run on, shared among local processes; a set
    OMP_NUM_THREADS is a person (or a test runner with several workers) sharing the machine
    on purpose, and is kept: more threads than cores spin and slow every process down."""
    if device.type != "cpu":
        return
    import os

    try:
        cores = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        cores = torch.get_num_threads()
    asked = os.environ.get("OMP_NUM_THREADS", "")
    if asked.isdigit() and int(asked) > 0:
        cores = int(asked)
    torch.set_num_threads(max(1, threads or cores // max(1, local_world)))


def start_outputs_at_mean(net: nn.Module, mean: torch.Tensor) -> None:
    """Every output layer (fc2) starts at the training targets' mean with zero weights.

    Why: steer and motor vary little (std ~0.04 on the sample), while the net's own start
    (weights x 0.1, bias 0.5) already spreads its outputs by ~0.06 around 0.5, so a short
    training spends its steps unlearning that noise and offset. Starting at the mean, the loss
    begins at the constant-prediction baseline and every step learns signal. Zero weights still
    train: fc2's gradient is error x features; the layers below get theirs from the next step.
    """
    with torch.no_grad():
        for head in (m for m in net.modules() if isinstance(m, Head)):
            head.fc2.weight.zero_()
            head.fc2.bias.copy_(head.to_z(mean.to(head.fc2.bias.dtype)))  # (20,) z: 0 if scaled


def make_optimizer(config: TrainConfig, params: Iterator[nn.Parameter]) -> torch.optim.Optimizer:
    """The paper's Adadelta (lr, rho, eps), or AdamW (lr, weight_decay)."""
    if config.optimizer == "adamw":
        return torch.optim.AdamW(params, lr=config.lr, weight_decay=config.weight_decay)
    return torch.optim.Adadelta(params, lr=config.lr, rho=config.rho, eps=config.eps)


def lr_factor(config: TrainConfig, step: int, total: int) -> float:
    """The learning rate at 0-based `step` of a member's `total`, as a factor of config.lr.

    constant: 1. cosine: linear warm-up over warmup_fraction of the steps, then a half cosine
    to 0. A function of the step alone, so a resumed training sets the same rates.
    """
    if config.schedule == "constant":
        return 1.0
    warm = int(config.warmup_fraction * total)
    if step < warm:
        return (step + 1) / warm
    return 0.5 * (1.0 + math.cos(math.pi * (step - warm) / max(1, total - warm)))


def _start_from(net: nn.Module, config: TrainConfig, k: int) -> None:
    """Fine-tuning: network k starts from a trained checkpoint's weights (DAgger retrains the
    model that drove); it must be the same kind of net over the same modes."""
    n = 1 if config.kind != "mtl" else len(config.mode_names)
    if len(config.init_from) != n:
        raise TrainError(f"init_from names {len(config.init_from)} checkpoint(s); a "
                         f"{config.kind} training of {n} network(s) needs {n}")
    path = Path(config.init_from[k])
    try:
        trained, meta = load_checkpoint(path)
    except (CheckpointError, OSError) as e:
        raise TrainError(f"cannot fine-tune from {path.name}: {e}") from None
    given = NetConfig.from_dict(meta["config"])
    if given.kind != config.kind or tuple(given.mode_names) != tuple(config.mode_names):
        raise TrainError(f"cannot fine-tune from {path.name}: it is a {given.kind} net over "
                         f"{', '.join(given.mode_names)}, this training a {config.kind} net "
                         f"over {', '.join(config.mode_names)}")
    wanted = getattr(net, "config", given)
    if given != wanted:
        differ = [f"{k} {v} (not {getattr(wanted, k)})" for k, v in vars(given).items()
                  if v != getattr(wanted, k)]
        raise TrainError(f"cannot fine-tune from {path.name}: its network has another shape: "
                         f"{', '.join(differ)}")
    try:
        net.load_state_dict(trained.state_dict())
    except RuntimeError as e:
        raise TrainError(f"cannot fine-tune from {path.name}: {_first_line(e)}") from None


def _scaling_of(config: TrainConfig, k: int) -> str:
    """Network k's target scaling: the config's, or when fine-tuning, its checkpoint's (a
    DAgger retraining keeps the scaling, and the mean and std, the model was trained with)."""
    if not config.init_from or len(config.init_from) <= k:
        return config.target_scaling
    try:
        return str(load_checkpoint_meta(Path(config.init_from[k]))["config"].get(
            "target_scaling", "none"))
    except (CheckpointError, OSError) as e:
        raise TrainError(f"cannot fine-tune from {Path(config.init_from[k]).name}: {e}") from None


def _build_members(config: TrainConfig, train_modes: torch.Tensor, device: torch.device,
                   dist: DistEnv, train_ds: MomentDataset) -> list[Member]:
    names = config.mode_names
    specs: list[tuple[str, int | None]]
    if config.kind == "mtl":
        specs = [(f"{config.run_name}-{m}", i) for i, m in enumerate(names)]
    else:
        specs = [(config.run_name, None)]
    members = []
    for k, (label, mode) in enumerate(specs):
        chosen = train_modes >= 0 if mode is None else train_modes == mode
        indices = torch.nonzero(chosen).flatten().tolist()
        if not indices:
            raise TrainError(f"no training moments of mode {names[mode or 0]!r}; label some "
                             "frames with it or drop it from mode_names")
        torch.manual_seed(config.seed * 1000 + k)  # same init whatever the resume point
        net = build_net(NetConfig(kind=config.kind, mode_names=names,
                                  target_scaling=_scaling_of(config, k)))
        if config.target_scaling == "zscore" and not config.init_from:
            targets = torch.from_numpy(train_ds.targets(indices))  # (n, 20), this net's share
            set_target_scaling(net, targets.mean(0), targets.std(0))
        if config.init_from:
            _start_from(net, config, k)
        elif config.output_init == "mean":
            start_outputs_at_mean(net, torch.from_numpy(train_ds.targets(indices).mean(0)))
        net = net.to(device)
        if config.channels_last:
            net = net.to(memory_format=torch.channels_last)
        if dist.world > 1:
            net = nn.parallel.DistributedDataParallel(
                net, device_ids=[device.index] if device.type == "cuda" else None)
        opt = make_optimizer(config, net.parameters())
        members.append(Member(label, mode, net, opt, indices))
    return members


def epoch_batches(config: TrainConfig, member_index: int, member: Member, all_modes: torch.Tensor,
                  epoch: int, steps: int, dist: DistEnv) -> list[list[int]]:
    """This process's `steps` batches (dataset indices) for one epoch: a function of seed+epoch.

    The mode-balanced sampler is cycled (re-seeded each pass) until `steps` batches are drawn,
    so every network sees the same number of moments whatever its data size.
    """
    modes = all_modes[member.indices].numpy()
    sampler = ModeBalancedBatchSampler(
        modes, config.batch_size // dist.world, seed=config.seed * 1000 + member_index,
        num_replicas=dist.world, rank=dist.rank, drop_last=True)
    batches: list[list[int]] = []
    cycle = 0
    while len(batches) < steps:
        sampler.set_epoch(epoch * 1000 + cycle)
        got = [[member.indices[i] for i in b] for b in sampler]
        if not got:
            raise TrainError(f"{member.label}: too few moments for batch size {config.batch_size}")
        batches.extend(got)
        cycle += 1
    return batches[:steps]


def _to_device(batch: dict, device: torch.device, config: TrainConfig,
               mode_map: ModeMap) -> tuple[torch.Tensor, ...]:
    """-> images (B, 12, 94, 168), one-hot mode (B, M, 13, 26), targets (B, 20), index (B,)."""
    fmt = torch.channels_last if config.channels_last else torch.contiguous_format
    images = batch["images"].to(device, non_blocking=True).contiguous(memory_format=fmt)
    index = mode_map(batch["mode_index"])  # (B,) positions in config.mode_names
    mode = mode_tensor(index, mode_map.n).to(device, non_blocking=True)  # (B, M, 13, 26)
    return images, mode, batch["targets"].to(device, non_blocking=True), index


def _autocast(device: torch.device, config: TrainConfig):  # noqa: ANN202 - a context manager
    return torch.autocast(device.type, dtype=torch.bfloat16, enabled=config.amp == "bf16")


def _loader(dataset: MomentDataset, batches: Sequence[list[int]], config: TrainConfig,
            device: torch.device) -> torch.utils.data.DataLoader:
    """Whole batches per fetch (MomentDataset.batch is faster than collating single moments)."""
    return torch.utils.data.DataLoader(
        dataset, sampler=batches, batch_size=None, num_workers=config.num_workers,
        pin_memory=device.type == "cuda")


def train_step(member: Member, batch: dict, device: torch.device, config: TrainConfig,
               mode_map: ModeMap) -> float:
    """One optimizer step on one batch; returns the batch's training loss (MSE over 20 outputs,
    in z units under target scaling zscore)."""
    images, mode, targets, _ = _to_device(batch, device, config, mode_map)
    member.net.train()
    member.optimizer.zero_grad(set_to_none=True)
    with _autocast(device, config):
        out = member.net(images, mode)  # (B, 20)
    loss = train_loss(to_z(member.module, out.float()), to_z(member.module, targets))
    loss.backward()
    nn.utils.clip_grad_norm_(member.net.parameters(), config.clip_norm)
    member.optimizer.step()
    return float(loss.detach())


@torch.no_grad()
def validate(members: list[Member], dataset: MomentDataset, config: TrainConfig,
             device: torch.device, dist: DistEnv, mode_map: ModeMap) -> dict:
    """Validation loss per mode and overall; MTL routes each moment to its mode's network."""
    acc = ModeLosses(config.mode_names)  # evaluate's sums: one validation loss
    for m in members:
        average_buffers(m.module, dist)
    used = torch.nonzero(mode_map(torch.as_tensor(dataset.behavioral)) >= 0).flatten().tolist()
    size = config.val_batch_size
    batches = [used[i:i + size] for i in range(0, len(used), size)]
    for m in members:
        m.module.eval()
    for batch in _loader(dataset, batches[dist.rank::dist.world], config, device):
        images, mode, targets, mode_index = _to_device(batch, device, config, mode_map)
        with _autocast(device, config):
            out = torch.empty_like(targets)
            for m in members:
                if m.mode is None:
                    out = m.module(images, mode).float()  # (B, 20)
                    break
                rows = (mode_index == m.mode).to(device)  # (B,) bool
                if bool(rows.any()):
                    out[rows] = m.module(images[rows], mode[rows]).float()  # (b, 20)
        acc.add(squared_errors(out, targets), mode_index.numpy())
    acc.sums = all_reduce_sum(torch.from_numpy(acc.sums), dist).numpy()
    acc.counts = all_reduce_sum(torch.from_numpy(acc.counts), dist).numpy()
    return acc.validation()


def state_path(config: TrainConfig) -> Path | None:
    return Path(config.models_dir) / f"{config.run_name}.state.pt" if config.save else None


def _save_state(config: TrainConfig, members: list[Member], epoch: int, step: int,
                partial: list[float], history: list[dict], fingerprint: str) -> None:
    import io

    path = state_path(config)
    assert path is not None  # only called when saving
    state = {
        "format": STATE_FORMAT,
        "key": json.dumps(config.resume_key(), sort_keys=True),
        "fingerprint": fingerprint,
        "epoch": epoch,  # the epoch in progress
        "step": step,  # steps of it already done (all members together)
        "partial": torch.tensor(partial, dtype=torch.float64),  # [loss sum, count] per member
        "history": json.dumps(history),
        "members": {m.label: {"model": m.module.state_dict(), "optim": m.optimizer.state_dict()}
                    for m in members},
        "rng": torch.get_rng_state(),
    }
    buf = io.BytesIO()
    torch.save(state, buf)
    write_atomic(path, buf.getvalue())


# what a state file holds, and of which type: anything else is not our state
STATE_TYPES: dict[str, type | tuple[type, ...]] = {
    "format": str, "key": str, "fingerprint": str, "epoch": int, "step": int,
    "partial": torch.Tensor, "history": str, "members": dict, "rng": torch.Tensor,
}


def _first_line(e: Exception) -> str:
    text = str(e).strip()
    return text.splitlines()[0][:200] if text else type(e).__name__


def read_state(path: Path) -> dict:
    """A resume state, loaded with weights_only=True: tensors, numbers and strings only.

    A state file is data like any other (it may come with a copied workspace): a pickle of
    anything else, a damaged file or one of another shape is a TrainError in one line. A
    symbolic link is refused too: it could point anywhere, the workspace holds the state itself.
    """
    try:
        refuse_link(path, "training state")
    except LinkError as e:
        raise TrainError(str(e)) from None
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # noqa: BLE001 - torch raises many types for a hostile or damaged file
        raise TrainError(f"{path}: not a training state that loads as plain tensors "
                         f"({_first_line(e)}); delete it or start fresh (--fresh)") from None
    if not isinstance(state, dict) or state.get("format") != STATE_FORMAT:
        raise TrainError(f"{path} is not a multinet-view training state")
    for key, kind in STATE_TYPES.items():
        if not isinstance(state.get(key), kind) or isinstance(state.get(key), bool):
            raise TrainError(f"{path}: the training state's {key!r} is damaged; delete it or "
                             "start fresh (--fresh)")
    return state


def _load_state(config: TrainConfig, members: list[Member], fingerprint: str) -> dict | None:
    path = state_path(config)
    if path is None or not config.resume or not path.exists():
        return None
    state = read_state(path)
    if state["key"] != json.dumps(config.resume_key(), sort_keys=True) or \
            state["fingerprint"] != fingerprint:
        raise TrainError(f"{path} was written by a different training (settings or data); "
                         "start fresh (resume=False, --fresh) or pick another name")
    for m in members:
        entry = state["members"].get(m.label, {"model": {}, "optim": {}})  # absent: KeyError below
        if not (isinstance(entry, dict) and isinstance(entry.get("model"), dict)
                and isinstance(entry.get("optim"), dict)):
            raise TrainError(f"{path}: the training state's 'members' is damaged; delete it or "
                             "start fresh (--fresh)")
    try:
        for m in members:
            m.module.load_state_dict(state["members"][m.label]["model"])
            m.optimizer.load_state_dict(state["members"][m.label]["optim"])
        torch.set_rng_state(state["rng"])
        json.loads(state["history"])
    except (KeyError, TypeError, ValueError, RuntimeError, RecursionError) as e:
        raise TrainError(f"{path} does not fit this training ({_first_line(e)}); delete it or "
                         "start fresh (--fresh)") from None
    return state


def member_score(member: Member, config: TrainConfig, record: dict) -> float | None:
    """The validation loss a network is kept by: an MTL network's own mode's, else overall."""
    if member.mode is None:
        return record.get("val_loss")
    return record.get("val_loss_per_mode", {}).get(config.mode_names[member.mode])


def improved(member: Member, config: TrainConfig, history: list[dict]) -> bool:
    """Whether the newest epoch should replace this network's checkpoint (`keep`)."""
    if config.keep == "last" or len(history) < 2:
        return True
    now = member_score(member, config, history[-1])
    before = [s for r in history[:-1] if (s := member_score(member, config, r)) is not None]
    return now is not None and (not before or now < min(before))


def _checkpoint_meta(config: TrainConfig, member: Member, epoch: int, history: list[dict],
                     fingerprint: str, provenance: dict) -> dict:
    """What a checkpoint says of itself; `provenance` is the labels it learned from
    (multinet.provenance.snapshot), which the split fingerprint leaves out. `epoch` is the
    epoch whose weights it holds (with keep=best, maybe not the last in `history`)."""
    meta = {
        "kind": config.kind, "modes": list(config.mode_names), "epoch": epoch,
        "epochs": config.epochs, "seed": config.seed, "split_fingerprint": fingerprint,
        "metrics": history[epoch - 1] if history else {}, "history": history,
        "keep": config.keep,
        "config": member.module.config.to_dict(), "train_config": config.to_dict(),
        "parameters": count_parameters(member.module), "name": config.run_name,
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "torch": torch.__version__,
        "provenance": provenance, "optimizer": config.optimizer, "schedule": config.schedule,
        "target_scaling": config.target_scaling,
    }
    if member.mode is not None:
        meta |= {"group": config.run_name, "mode": config.mode_names[member.mode]}
    return meta


def _labels_snapshot(config: TrainConfig, dataset: MomentDataset) -> dict:
    """The labels the datasets were indexed with; refused if an edit landed in between."""
    snap = snapshot(config.runs)
    versions = [e["labels_version"] for e in snap["runs"]]
    if versions != list(dataset.labels_versions):
        changed = [e["run"] for e, v in zip(snap["runs"], dataset.labels_versions, strict=True)
                   if e["labels_version"] != v]
        raise TrainError(f"the labels of {', '.join(changed)} changed while training started; "
                         "start it again")
    return snap


def checkpoint_paths(config: TrainConfig) -> list[Path]:
    folder = Path(config.models_dir or ".")
    if config.kind == "mtl":
        return [folder / f"{config.run_name}-{m}.safetensors" for m in config.mode_names]
    return [folder / f"{config.run_name}.safetensors"]


def _emit(on_event: OnEvent | None, dist: DistEnv, event: Event) -> None:
    if on_event is not None and dist.rank == 0:
        on_event(event)


def iter_train(config: TrainConfig) -> Iterator[Event]:
    """The same training as `train`, as an iterator of its progress events (runs in a thread)."""
    import queue
    import threading

    q: queue.Queue = queue.Queue(maxsize=1024)
    done = object()

    def work() -> None:
        try:
            train(config, q.put)
        except BaseException as e:  # handed to the consumer, raised there
            q.put(e)
        q.put(done)

    threading.Thread(target=work, daemon=True).start()
    while (item := q.get()) is not done:
        if isinstance(item, BaseException):
            raise item
        yield item


def train(config: TrainConfig, on_event: OnEvent | None = None) -> TrainResult:
    """Train (or resume) one model; events are JSON-able dicts: start, step, state, epoch, done."""
    dist = setup_distributed()
    try:
        return _train(config, on_event, dist)
    finally:
        teardown_distributed(dist)


def check_validation(config: TrainConfig) -> None:
    """Refuse a split that leaves a mode it trains on without validation moments.

    An experiment calls this before its first trial: that mode's loss would be NaN, printed as
    `-`, and the experiment would exit 0 having compared nothing. A plain `train` still runs
    (its validation loss is then `-`), so a small workspace can train at all. A mode with no
    moments at all is not trained and needs none.
    """
    if not config.runs:
        raise TrainError("no run files to train on; record or simulate runs first")
    runs = [Path(r) for r in config.runs]
    try:
        mode_map = ModeMap(config.mode_names, config.run_name)
    except ModeMapError as e:
        raise TrainError(str(e)) from None
    train_modes, val_modes = (
        mode_map(torch.as_tensor(MomentDataset(runs, config.moments, split=split).behavioral))
        for split in ("train", "val"))
    n = len(config.mode_names)
    trained = torch.bincount(train_modes[train_modes >= 0].long(), minlength=n).tolist()
    held = torch.bincount(val_modes[val_modes >= 0].long(), minlength=n).tolist()
    missing = [m for m, t, v in zip(config.mode_names, trained, held, strict=True) if t and not v]
    if not missing:
        return
    if not any(held):
        what, more = "any mode", "longer runs"
    else:
        what = "mode " + ", ".join(missing)
        more = f"longer runs of {'those modes' if len(missing) > 1 else 'that mode'}"
    raise TrainError(
        f"no validation moments for {what}: the split holds out "
        f"{config.moments.val_fraction:.0%} of each run in contiguous "
        f"{config.moments.segment_frames}-frame segments; add {more}, lower --segment-frames "
        f"or raise --val-fraction")


def _train(config: TrainConfig, on_event: OnEvent | None, dist: DistEnv) -> TrainResult:
    device = dist.device if dist.world > 1 else choose_device(config.device)
    configure_threads(device, config.threads, dist.local_world)
    if config.batch_size % dist.world:
        raise TrainError(f"batch_size {config.batch_size} does not split over {dist.world} procs")
    if not config.runs:
        raise TrainError("no run files to train on; record or simulate runs first")
    moments = replace(config.moments)
    train_ds = MomentDataset([Path(r) for r in config.runs], moments, split="train")
    val_ds = MomentDataset([Path(r) for r in config.runs], moments, split="val")
    if len(train_ds) < config.batch_size:
        raise TrainError(f"{len(train_ds)} training moments, fewer than batch size "
                         f"{config.batch_size}; lower --batch-size or add runs")
    fingerprint = train_ds.fingerprint()
    provenance = _labels_snapshot(config, train_ds)
    try:  # the dataset's BehavioralMode -> positions in config.mode_names (-1: not trained)
        mode_map = ModeMap(config.mode_names, config.run_name)
    except ModeMapError as e:
        raise TrainError(str(e)) from None
    all_modes = mode_map(torch.as_tensor(train_ds.behavioral))  # (N,) -1: mode not trained
    members = _build_members(config, all_modes, device, dist, train_ds)
    used = sum(len(m.indices) for m in members)
    steps = (config.moments_per_epoch or used) // config.batch_size
    total = steps * len(members)
    history: list[dict] = []
    start_epoch, start_step, partial = 0, 0, [0.0] * (2 * len(members))
    state = _load_state(config, members, fingerprint)
    if state is not None:
        start_epoch, start_step = int(state["epoch"]), int(state["step"])
        partial, history = state["partial"].tolist(), json.loads(state["history"])
    params = count_parameters(members[0].module) * len(members)
    _emit(on_event, dist, {
        "type": "start", "name": config.run_name, "kind": config.kind, "epochs": config.epochs,
        "epoch": start_epoch, "step": start_step, "steps": total, "parameters": params,
        "train_moments": len(train_ds), "val_moments": len(val_ds), "device": str(device),
        "world_size": dist.world, "resumed": state is not None, "history": list(history)})
    for epoch in range(start_epoch, config.epochs):
        t0 = time.perf_counter()
        for k, member in enumerate(members):
            first = max(0, start_step - k * steps) if epoch == start_epoch else 0
            if first >= steps:
                continue
            batches = epoch_batches(config, k, member, all_modes, epoch, steps, dist)[first:]
            for j, batch in enumerate(_loader(train_ds, batches, config, device), start=first):
                rate = config.lr * lr_factor(config, epoch * steps + j, config.epochs * steps)
                for group in member.optimizer.param_groups:
                    group["lr"] = rate
                loss = train_step(member, batch, device, config, mode_map)
                partial[2 * k] += loss
                partial[2 * k + 1] += 1
                done_steps = k * steps + j + 1
                _emit(on_event, dist, {"type": "step", "epoch": epoch, "step": done_steps,
                                       "steps": total, "train_loss": loss, "member": member.label})
                if config.save and done_steps % config.save_every_steps == 0 and done_steps < total:
                    if dist.rank == 0:
                        _save_state(config, members, epoch, done_steps, partial, history,
                                    fingerprint)
                    _emit(on_event, dist, {"type": "state", "epoch": epoch, "step": done_steps})
        metrics = validate(members, val_ds, config, device, dist, mode_map)
        losses = [partial[2 * k] / max(partial[2 * k + 1], 1) for k in range(len(members))]
        record = {"epoch": epoch + 1, "train_loss": sum(losses) / len(losses), **metrics,
                  "seconds": time.perf_counter() - t0}
        if config.kind == "mtl":
            record["train_loss_per_mode"] = dict(zip(config.mode_names, losses, strict=True))
        history.append(record)
        partial = [0.0] * (2 * len(members))
        if config.save and dist.rank == 0:
            for member, path in zip(members, checkpoint_paths(config), strict=True):
                if not improved(member, config, history):
                    continue
                meta = _checkpoint_meta(config, member, epoch + 1, history, fingerprint,
                                        provenance)
                dtype = torch.float16 if config.checkpoint_dtype == "float16" else None
                save_checkpoint(path, member.module, meta, dtype=dtype)
            _save_state(config, members, epoch + 1, 0, partial, history, fingerprint)
        _emit(on_event, dist, {"type": "epoch", "epoch": epoch + 1, "epochs": config.epochs,
                               "step": total, "steps": total, **record})
    paths = checkpoint_paths(config) if config.save else []
    if config.save and not config.keep_state and dist.rank == 0:
        state_path(config).unlink(missing_ok=True)  # type: ignore[union-attr]
    _emit(on_event, dist, {"type": "done", "epoch": config.epochs, "name": config.run_name,
                           "paths": [str(p) for p in paths], "history": history,
                           "parameters": params})
    return TrainResult(config.run_name, config.kind, paths, history, params,
                       (start_epoch, start_step) if state is not None else None,
                       [m.module for m in members], provenance)


def parameter_digest(nets: Sequence[nn.Module]) -> str:
    """A short hash of all weights: equal digests mean equal networks (used across ranks)."""
    import hashlib

    h = hashlib.sha256()
    for net in nets:
        for key, value in sorted(net.state_dict().items()):
            h.update(key.encode())
            h.update(value.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()[:16]


def main(argv: Sequence[str] | None = None) -> int:
    """`python -m multinet.train CONFIG.json`, or under torchrun for several processes/GPUs.

    CONFIG.json holds TrainConfig fields. Each process prints its rank and a digest of the
    trained weights, so a run can be checked to have kept every replica identical.
    """
    import argparse
    import sys

    parser = argparse.ArgumentParser(prog="python -m multinet.train", description=main.__doc__)
    parser.add_argument("config", type=Path, help="a JSON file of TrainConfig fields")
    args = parser.parse_args(argv)
    try:
        config = TrainConfig.from_dict(json.loads(args.config.read_text()))
    except (OSError, ValueError, TypeError) as e:
        print(f"multinet.train: bad config {args.config}: {e}", file=sys.stderr)
        return 2

    def log(event: Event) -> None:
        if event["type"] in ("start", "epoch"):  # history: start (resumed) and done hold it
            print(json.dumps({k: v for k, v in event.items() if k != "history"}), flush=True)

    result = train(config, log)
    import os

    rank, world = os.environ.get("RANK", "0"), os.environ.get("WORLD_SIZE", "1")
    print(f"rank {rank}/{world} done: parameter digest {parameter_digest(result.nets)}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
