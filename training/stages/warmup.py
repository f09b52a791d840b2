"""`warmup` stage: train the texture completer on weakly supervised sample sets (sec. 3.1).

Data: a training `TexturePool` (SyntheticHands seed `data.train_seed`) and a held-out pool
(`data.heldout_seed`), both rendered once and cached under `data.pool_dir`; every batch is
drawn from `np.random.default_rng([seed, step])`, so a resumed run sees exactly the batches
an uninterrupted one would. Optimiser AdamW, linear warm-up then cosine decay.
Outputs in the stage dir: `checkpoints/` (resumable, config next to each), `tb/`
(TensorBoard scalars), `scalars.jsonl` (the same scalars, for scripts), `completer.pt`
(final weights + config: what `models/texture_completer.pt` is a copy of).
`init_from`: a fresh run (no checkpoint yet) starts from another completer's weights (a
`save_completer` file of the same architecture) instead of random ones: a retraining on new
renders or a new loss then costs a fraction of a from-scratch run; a resumed run ignores it.
Weights whose shapes differ (a narrower head than the file's) start fresh, as do missing
ones; the file's weights the model has no place for (a branch it drops) are left out.
`distill_from`: another completer (a `save_completer` file) whose textures the model also
learns to match on the whole layout, weighted by `train.lambda_distill`: its output on the
same batch is a dense target, so a cheaper design can learn a trained one's behaviour in
fewer steps than the sparse ground truth alone teaches it.
"""

from __future__ import annotations

import json
import logging
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from handtex.metrics import l1_255
from handtex.observed_texture import keep_observed
from training.checkpoint import resume, seed_everything
from training.config import to_dict
from training.step_loop import train_steps
from training.texture.completer import CompleterConfig, TextureCompleter, count_parameters
from training.texture.losses import masked_l1, weak_loss
from training.texture.samples import (
    PerturbConfig,
    SampleConfig,
    TexturePool,
    WarmupSampler,
    cached_pool,
    collate,
    pool_path,
    view_item,
)

log = logging.getLogger(__name__)


@dataclass
class DataConfig:
    """Attributes: pool sizes and seeds (train and held-out never share a seed), where pools
    are cached (relative to the working directory; "" = no cache), the engine preset that
    renders them (`training.synth.presets`; "" = the engine's defaults), the sampling and the
    perturbation of the ground-truth meshes used for the "perturbed_gt" source."""

    train_seed: int = 0
    train_count: int = 1000
    heldout_seed: int = 1_000_003
    heldout_count: int = 32
    pool_dir: str = "runs/pools"
    engine_preset: str = ""
    sampling: SampleConfig = field(default_factory=SampleConfig)
    perturb: PerturbConfig = field(default_factory=PerturbConfig)


@dataclass
class TrainConfig:
    """Attributes: optimisation (steps, batch, AdamW lr / weight decay, warm-up steps, grad
    clip), the loss weight lambda_freq, torch threads, and how often to log / evaluate /
    checkpoint (in steps; the last step always checkpoints)."""

    steps: int = 4000
    batch_size: int = 16
    lr: float = 2e-3
    weight_decay: float = 0.01
    warmup_steps: int = 200
    grad_clip: float = 1.0
    lambda_freq: float = 0.5
    threads: int = 2
    log_every: int = 20
    eval_every: int = 250
    checkpoint_every: int = 200
    keep_checkpoints: int = 3
    max_minutes: float = 0.0  # stop (with a checkpoint) after this wall time; 0 = no limit
    train_only: str = (
        ""  # train only parameters under these module prefixes ("head,coarse"); "" = all
    )
    lambda_distill: float = 1.0  # the weight of the match to `distill_from`'s textures


@dataclass
class Config:
    """The `warmup` section of a run config (`init_from`, `distill_from`: module docstring;
    "" = random weights, no teacher)."""

    seed: int = 0
    init_from: str = ""
    distill_from: str = ""
    model: CompleterConfig = field(default_factory=CompleterConfig)
    data: DataConfig = field(default_factory=DataConfig)
    train: TrainConfig = field(default_factory=TrainConfig)


def lr_lambda(cfg: TrainConfig):
    def f(step: int) -> float:
        if step < cfg.warmup_steps:
            return (step + 1) / cfg.warmup_steps
        t = (step - cfg.warmup_steps) / max(1, cfg.steps - cfg.warmup_steps)
        return 0.02 + 0.98 * 0.5 * (1 + math.cos(math.pi * min(1.0, t)))

    return f


class ScalarLog:
    """TensorBoard scalars when `tensorboard` is installed, and always a JSONL copy."""

    def __init__(self, directory: Path) -> None:
        self.jsonl = (directory / "scalars.jsonl").open("a")
        try:
            from torch.utils.tensorboard import SummaryWriter

            self.tb = SummaryWriter(str(directory / "tb"))
        except ImportError:  # optional: the `train` extra installs it
            log.warning("tensorboard not installed: scalars only in scalars.jsonl")
            self.tb = None

    def write(self, step: int, scalars: dict[str, float]) -> None:
        self.jsonl.write(json.dumps({"step": step, **scalars}) + "\n")
        self.jsonl.flush()
        if self.tb is not None:
            for k, v in scalars.items():
                self.tb.add_scalar(k, v, step)

    def close(self) -> None:
        self.jsonl.close()
        if self.tb is not None:
            self.tb.close()


def complete(
    model: TextureCompleter, batch: dict[str, torch.Tensor], surface: torch.Tensor | None = None
) -> torch.Tensor:
    """The model on a `collate` batch (with its `fill` when the model takes one, and its
    surface input when given; the model computes it from the samples otherwise)."""
    return model(batch["uv"], batch["rgb"], batch["valid"], batch.get("fill"), surface)


def warmup_losses(
    model: TextureCompleter,
    batch: dict[str, torch.Tensor],
    tc: TrainConfig,
    teacher: TextureCompleter | None = None,
    layout: torch.Tensor | None = None,
) -> dict[str, torch.Tensor]:
    """The step's losses: `weak_loss` on the batch's targets, plus with a `teacher` the
    masked L1 to its textures (no gradient) over the `layout` (T, T) bool texels, weighted
    by `tc.lambda_distill` ("distill", in the loss)."""
    # the surface fill (numpy, the step's dearest input) once for both when they read the
    # same one
    shared = teacher is not None and model.surface_input is not None
    shared = shared and (teacher.surface_input, teacher.config.surface_size) == (
        model.surface_input,
        model.config.surface_size,
    )
    surface = model.surface_of(batch["uv"], batch["rgb"], batch["valid"]) if shared else None
    pred = complete(model, batch, surface)
    losses = weak_loss(pred, batch["target"], batch["mask"], tc.lambda_freq)
    if teacher is not None:
        with torch.no_grad():
            target = complete(teacher, batch, surface)
        mask = layout.expand(pred.shape[0], 1, *layout.shape)
        losses["distill"] = masked_l1(pred, target, mask)
        losses["loss"] = losses["loss"] + tc.lambda_distill * losses["distill"]
    return losses


def load_matching(
    model: TextureCompleter, state: dict[str, torch.Tensor]
) -> tuple[list[str], list[str]]:
    """Load the entries of `state` whose names and shapes `model` shares; returns (the
    model's weights left as they were: new, or of another shape; the entries of `state` it
    has no place for: a branch the model drops). Raises ValueError when none is shared (a
    file of another design altogether)."""
    own = model.state_dict()
    same = {k: v for k, v in state.items() if k in own and v.shape == own[k].shape}
    if not same:
        raise ValueError("no weight of this model's names and shapes")
    model.load_state_dict(same, strict=False)
    return sorted(set(own) - set(same)), sorted(set(state) - set(own))


@torch.no_grad()
def evaluate(
    model: TextureCompleter, pool: TexturePool, counts: list[int | None], seed: int, batch: int = 8
) -> dict[str, float]:
    """Mean L1 (0-255, valid texels) against the full ground truth on the held-out views:
    `l1_*` of the network's output, `l1_kept_*` with the input texels kept (what the service
    returns, `handtex.observed_texture.keep_observed`)."""
    model.eval()
    out = {}
    for count in counts:
        rng = np.random.default_rng([seed, count or 0])
        errors, kept = [], []
        for start in range(0, len(pool), batch):
            stop = min(len(pool), start + batch)
            items = [view_item(pool, i, count, rng) for i in range(start, stop)]
            b = collate(items, fill=model.takes_fill)
            pred = complete(model, b).permute(0, 2, 3, 1).numpy()
            for p, it in zip(pred, items, strict=True):
                errors.append(l1_255(p, it.texture, pool.mask))
                merged = keep_observed(p, it.uv, it.rgb, pool.mask)
                kept.append(l1_255(merged, it.texture, pool.mask))
        out[f"heldout/l1_{count or 'all'}"] = float(np.mean(errors))
        out[f"heldout/l1_kept_{count or 'all'}"] = float(np.mean(kept))
    model.train()
    return out


def save_completer(path: Path, model: TextureCompleter, step: int, config: dict) -> None:
    """Weights + the completer config + provenance, the format `load_completer` reads."""
    tmp = path.with_name(path.name + ".tmp")
    torch.save(
        {
            "model": model.state_dict(),
            "completer": to_dict(model.config),
            "step": step,
            "config": config,
        },
        tmp,
    )
    tmp.replace(path)


def load_completer(path: str | Path) -> TextureCompleter:
    """A `TextureCompleter` from `save_completer`'s file, in eval mode."""
    from training.config import from_dict

    state = torch.load(path, map_location="cpu", weights_only=False)
    model = TextureCompleter(from_dict(CompleterConfig, state["completer"]))
    model.load_state_dict(state["model"])
    return model.eval()


def run(cfg: Config, run_dir: Path) -> dict[str, float]:
    """Train (or resume) the completer; returns the final held-out metrics."""
    run_dir.mkdir(parents=True, exist_ok=True)
    tc = cfg.train
    torch.set_num_threads(tc.threads)
    seed_everything(cfg.seed)
    pool_dir = Path(cfg.data.pool_dir) if cfg.data.pool_dir else None
    d = cfg.data

    def pool(seed: int, count: int) -> TexturePool:
        # Lit textures only for a training pool whose mix draws "lit_view" items.
        lit = seed == d.train_seed and d.sampling.draws_lit
        path = pool_path(pool_dir, "pool", seed, count, d.engine_preset, lit) if pool_dir else None
        return cached_pool(path, seed, count, d.perturb, preset=d.engine_preset, lit=lit)

    train_pool, heldout = pool(d.train_seed, d.train_count), pool(d.heldout_seed, d.heldout_count)
    model = TextureCompleter(cfg.model)
    sampler = WarmupSampler(train_pool, d.sampling, fill=model.takes_fill)
    log.info("completer: %d parameters (%s)", count_parameters(model), cfg.model)
    params = list(model.parameters())
    if tc.train_only:  # e.g. the residual head over a frozen warmed-up prior
        for name, p in model.named_parameters():
            p.requires_grad_(name.split(".")[0] in tc.train_only.split(","))
        params = [p for p in params if p.requires_grad]
        log.info("training %d parameters of %s only", sum(p.numel() for p in params), tc.train_only)
    optimizer = torch.optim.AdamW(params, lr=tc.lr, weight_decay=tc.weight_decay)
    scheduler = torch.optim.lr_scheduler.LambdaLR(optimizer, lr_lambda(tc))
    resolved = {"stage": "warmup", **to_dict(cfg)}
    ckpt_dir = run_dir / "checkpoints"
    start = resume(ckpt_dir, model, optimizer, scheduler)
    if start == 0 and cfg.init_from:
        # Non-strict: a residual model (`fill: pullpush`) starts from a plain completer's
        # weights, its head from zero (the fill itself); a narrower head starts fresh.
        try:
            fresh, dropped = load_matching(model, load_completer(cfg.init_from).state_dict())
        except ValueError as err:
            raise ValueError(f"{cfg.init_from}: {err}") from err
        log.info(
            "fresh run: weights from %s (new: %s; not in this model: %s)",
            cfg.init_from,
            fresh or "none",
            dropped or "none",
        )
    teacher = None
    if cfg.distill_from:
        teacher = load_completer(cfg.distill_from)
        for p in teacher.parameters():
            p.requires_grad_(False)
        log.info("distilling %s (lambda %g)", cfg.distill_from, tc.lambda_distill)
    layout = torch.from_numpy(np.asarray(train_pool.mask, bool))
    scalars = ScalarLog(run_dir)
    step, metrics = train_steps(
        desc="warmup",
        tc=tc,
        seed=cfg.seed,
        start=start,
        model=model,
        optimizer=optimizer,
        scheduler=scheduler,
        ckpt_dir=ckpt_dir,
        resolved=resolved,
        scalars=scalars,
        batch=sampler.batch,
        losses=lambda b: warmup_losses(model, b, tc, teacher, layout),
        evaluate=lambda: evaluate(model, heldout, [1000, None], cfg.seed),
        save=lambda done, _: save_completer(run_dir / "completer.pt", model, done, resolved),
        postfix=lambda row: {"loss": f"{row['train/loss']:.4f}", "l1": f"{row['train/l1']:.4f}"},
        extra_row=lambda b: {"train/samples_L": float(b["uv"].shape[1])},
    )
    scalars.close()
    if start >= tc.steps:
        log.info("already trained to step %d", start)
    if not (run_dir / "completer.pt").exists() or start >= tc.steps:
        save_completer(run_dir / "completer.pt", model, max(start, step + 1), resolved)
    return metrics
