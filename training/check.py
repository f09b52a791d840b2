"""Check a run config before anything trains (`python -m training.run --config FILE --check`).

Five groups of checks, in this order; each check is one line (`Check.line`):
- schema: the top-level keys, `stages`, and every stage section (listed or not) parsed into
  its typed `Config`: unknown keys and wrong types are refused with their dotted path
  (`finetune.train.stepz`), and values outside what a stage implements (variant, preset,
  data source, engine preset, device name, the completer's architecture) by the stage's own
  validation;
- chain: each listed stage's inputs from another stage (finetune's `init: base` and
  `completer: warmup`, evaluate's `regressor: finetune`) come from a stage listed before it,
  or from an earlier run's file in `run_dir`;
- files: every file, folder and glob the listed stages name exists (relative to the working
  directory, as the run reads them), or the line says what produces it;
- device: the device each listed stage asks for is there;
- data: one batch of each listed stage's data loads (rendered, or read from shards / .npz).
Every check of a group runs (so one pass lists every missing file), and the first group with
a failure ends the check with `ConfigCheckError`: a later group would only repeat its cause
(no device check for a config whose files are missing). `training.run` runs all five before
its first step.
"""

from __future__ import annotations

import dataclasses
import itertools
import logging
import os
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from training.config import from_dict, unknown_key_message
from training.stages import STAGES, get_stage

log = logging.getLogger(__name__)

GROUPS = ("schema", "chain", "files", "device", "data")
TOP_LEVEL = ("run_dir", "seed", "stages")
# training.distributed.init puts a single process on "cuda" and rank r on cuda:LOCAL_RANK,
# so an index in the config would not be honoured; CUDA_VISIBLE_DEVICES picks the GPUs.
DEVICES = ("auto", "cpu", "cuda")
# What each stage leaves in run_dir/<stage> for a later one (training.stages.*).
OUTPUTS = {
    "base": "regressor.pt",
    "warmup": "completer.pt",
    "finetune": "regressor.pt",
    "keypoints": "keypoint_regressor.pt",
}
# Where each kind of input comes from, for the line that says it is missing.
PRODUCED_BY = {
    "asset": "build a MANO asset from MANO_RIGHT.pkl with `python -m handtex.assets build-mano "
    "--mano MANO_RIGHT.pkl --out {path}` (MANO's licence forbids shipping it)",
    "hamer_checkpoint": "HaMeR's checkpoint: `bash fetch_demo_data.sh` in a HaMeR checkout "
    "unpacks its `_DATA/`, which holds _DATA/hamer_ckpts/checkpoints/hamer.ckpt",
    "regressor": "written by a `base` or `finetune` stage as run_dir/<stage>/regressor.pt "
    "(the committed default: models/regressor.pt)",
    "completer": "written by the `warmup` stage as run_dir/warmup/completer.pt (the committed "
    "default: models/texture_completer.pt)",
    "keypoint_regressor": "written by the `keypoints` stage (configs/keypoints_cpu.yaml; the "
    "committed one: models/keypoint_regressor.pt)",
    "shards": "written by `python -m training.synth --out DIR --count N`",
    "hamer_shards": "HaMeR's training shards: `./download_training_data.sh` in a HaMeR "
    "checkout fills hamer_training_data/dataset_tars/",
    "hamer_npz": "HaMeR's evaluation metadata: hamer_evaluation_data.tar.gz (HaMeR's README, "
    "Evaluation), unpacked into hamer_evaluation_data/",
    "image_root": "the dataset's images (HInt: github.com/ddshan/hint; FreiHAND and HO-3D from "
    "their sites), the folder the .npz's image names are relative to",
    "model_dir": "the committed models/ folder (the front end's ONNX graphs)",
}


@dataclass(frozen=True)
class Check:
    """One checked thing: its group, the config key (dotted path) and what was found."""

    group: str
    key: str
    ok: bool
    message: str

    def line(self) -> str:
        return f"{'ok' if self.ok else 'FAIL':<4} {self.group:<6} {self.key}: {self.message}"


class ConfigCheckError(Exception):
    """The first group with a failing check: `group`, `failed` (every failing check in it)."""

    def __init__(self, group: str, failed: list[Check]) -> None:
        self.group, self.failed = group, failed
        what = "; ".join(f"{c.key}: {c.message}" for c in failed)
        super().__init__(f"{len(failed)} {group} check(s) failed: {what}")


@dataclass
class _Context:
    config: dict[str, Any]
    parsed: dict[str, Any] = field(default_factory=dict)  # stage name -> its Config

    @property
    def listed(self) -> list[str]:
        return [s for s in self.config.get("stages") or [] if s in self.parsed]

    @property
    def run_dir(self) -> Path:
        return Path(self.config["run_dir"])


def stage_section(config: dict[str, Any], name: str) -> dict[str, Any]:
    """A stage's section as `from_dict` takes it: the top-level `seed` unless it sets one."""
    section = dict(config.get(name) or {})
    section.setdefault("seed", config.get("seed", 0))
    return section


def parse_stage(config: dict[str, Any], name: str) -> Any:
    """The stage's typed `Config` (raises KeyError / TypeError naming the dotted key)."""
    return from_dict(get_stage(name).Config, stage_section(config, name), name)


def _error_check(group: str, key: str, err: BaseException) -> Check:
    """A failed check from an exception whose message may start with its own dotted key."""
    text = str(err.args[0]) if isinstance(err, KeyError) and err.args else str(err)
    head, sep, rest = text.partition(": ")
    if sep and (head == key or head.startswith(key + ".") or head.startswith(key + "[")):
        return Check(group, head, False, rest)
    return Check(group, key, False, text)


# --- schema -----------------------------------------------------------------------------


def _check_device(key: str, device: str) -> None:
    if device not in DEVICES:
        raise ValueError(
            f"{key}: {device!r} is not one of {DEVICES} (a GPU index is not honoured: "
            "choose GPUs with CUDA_VISIBLE_DEVICES)"
        )


def _check_data(key: str, data) -> None:
    from training.data.torch_dataset import SOURCES

    if data.source not in SOURCES:
        raise ValueError(f"{key}.source: {data.source!r} is not one of {SOURCES}")
    if data.source != "synthetic" and not data.paths:
        raise ValueError(f"{key}.paths: source {data.source!r} needs shard paths or globs")


def _check_completer(key: str, model) -> None:
    from training.texture.completer import TextureCompleter

    try:
        TextureCompleter(model)  # its constructor validates the architecture (~1M params)
    except ValueError as err:
        raise ValueError(f"{key}: {err}") from err


def _check_engine_preset(key: str, name: str) -> None:
    from training.synth.presets import preset

    try:
        preset(name)
    except KeyError as err:
        raise ValueError(f"{key}: {err}") from err


def _validate(name: str, cfg) -> str:
    """Values a stage implements; returns what the line says about a valid section."""
    from training.models.regressor import get_preset

    if name == "base":
        _check_device("base.device", cfg.device)
        try:
            get_preset(cfg.model.preset)
        except ValueError as err:
            raise ValueError(f"base.model.preset: {err}") from err
        if cfg.model.hamer_checkpoint and cfg.model.init:
            raise ValueError("base.model: set hamer_checkpoint or init, not both (init wins)")
        if cfg.model.hamer_checkpoint and cfg.model.preset != "hamer-h":
            raise ValueError(
                "base.model.preset: a HaMeR checkpoint holds ViT-H weights: preset must be "
                f"hamer-h, got {cfg.model.preset!r}"
            )
        _check_data("base.data", cfg.data)
        return f"preset {cfg.model.preset}, {cfg.data.source} data, {cfg.train.steps} steps"
    if name == "warmup":
        from training.texture.samples import SOURCES

        _check_completer("warmup.model", cfg.model)
        if cfg.data.engine_preset:
            _check_engine_preset("warmup.data.engine_preset", cfg.data.engine_preset)
        sampling = cfg.data.sampling
        n = len(sampling.mix)  # 3 weights: no "lit_view"
        if n not in (3, len(SOURCES)) or min(sampling.mix) < 0 or sum(sampling.mix) <= 0:
            raise ValueError(
                f"warmup.data.sampling.mix: {len(SOURCES)} (or 3) non-negative weights "
                f"{SOURCES}, not all 0; got {sampling.mix}"
            )
        if not 0 < sampling.min_samples <= sampling.max_samples:
            raise ValueError(
                "warmup.data.sampling: need 0 < min_samples <= max_samples, got "
                f"{sampling.min_samples} and {sampling.max_samples}"
            )
        return f"completer K={cfg.model.layers}, e={cfg.model.embed_exp}, {cfg.train.steps} steps"
    if name == "finetune":
        from training.stages.finetune import validate

        validate(cfg)
        _check_device("finetune.device", cfg.device)
        if cfg.variant == "H&M*":
            _check_completer("finetune.completer_model", cfg.completer_model)
        if cfg.regressor == "image":
            _check_data("finetune.data", cfg.data)
            steps = cfg.train.steps
        else:
            _check_engine_preset("finetune.keypoints.renders.preset", cfg.keypoints.renders.preset)
            steps = cfg.keypoints.train.steps
        return f"{cfg.regressor} regressor, variant {cfg.variant}, {steps} steps"
    if name == "evaluate":
        if cfg.regressor.startswith("mean:"):
            try:
                get_preset(cfg.regressor.removeprefix("mean:"))
            except ValueError as err:
                raise ValueError(f"evaluate.regressor: {err}") from err
        sets = f"{cfg.heldout_count} synthetic hands + {len(cfg.npz)} .npz sets"
        return f"regressor {cfg.regressor}, {sets}"
    if name == "keypoints":
        return f"{cfg.train.steps} steps of batch {cfg.train.batch_size}"
    return "parsed"


def _schema(ctx: _Context) -> Iterator[Check]:
    config = ctx.config
    known = set(TOP_LEVEL) | set(STAGES)
    for key in config:
        if key not in known:
            msg = unknown_key_message(str(key), known, "unknown top-level key")
            yield Check("schema", str(key), False, msg.partition(": ")[2])
    run_dir = config.get("run_dir")
    if not isinstance(run_dir, str) or not run_dir:
        yield Check("schema", "run_dir", False, f"expected a folder name, got {run_dir!r}")
    else:
        yield Check("schema", "run_dir", True, run_dir)
    seed = config.get("seed", 0)
    if not isinstance(seed, int) or isinstance(seed, bool):
        yield Check("schema", "seed", False, f"expected int, got {seed!r}")
    stages = config.get("stages")
    if not isinstance(stages, list) or not stages:
        yield Check("schema", "stages", False, f"expected a list of stages, got {stages!r}")
        stages = []
    else:
        bad = [s for s in stages if s not in STAGES]
        twice = sorted({s for s in stages if stages.count(s) > 1})
        if bad:
            msg = "; ".join(unknown_key_message(str(s), set(STAGES), "unknown stage") for s in bad)
            yield Check("schema", "stages", False, msg)
        elif twice:
            yield Check("schema", "stages", False, f"listed more than once: {twice}")
        else:
            yield Check("schema", "stages", True, " -> ".join(stages))
    for name in STAGES:
        if name not in config and name not in stages:
            continue
        listed = "" if name in stages else " (not in stages: parsed, not run)"
        if not isinstance(config.get(name) or {}, dict):
            yield Check("schema", name, False, f"expected a mapping, got {config[name]!r}")
            continue
        try:
            cfg = parse_stage(config, name)
            summary = _validate(name, cfg)
        except (KeyError, TypeError, ValueError) as err:
            yield _error_check("schema", name, err)
            continue
        ctx.parsed[name] = cfg
        yield Check("schema", name, True, summary + listed)


# --- chain ------------------------------------------------------------------------------


def _stage_inputs(ctx: _Context) -> Iterator[tuple[str, str, str, bool]]:
    """(consumer stage, key, producer stage, optional) for each input a stage reads from
    another (the values that name a stage instead of a path)."""
    for name in ctx.listed:
        cfg = ctx.parsed[name]
        if name == "finetune":
            if cfg.regressor == "image" and cfg.init == "base":
                yield name, "finetune.init", "base", False
            if cfg.variant != "control" and cfg.completer == "warmup":
                # H&M* only copies the warmed-up architecture when there is one
                yield name, "finetune.completer", "warmup", cfg.variant == "H&M*"
        if name == "evaluate" and cfg.regressor in ("base", "finetune"):
            yield name, "evaluate.regressor", cfg.regressor, False


def _chain(ctx: _Context) -> Iterator[Check]:
    order = ctx.listed
    found = False
    for consumer, key, producer, optional in _stage_inputs(ctx):
        found = True
        path = ctx.run_dir / producer / OUTPUTS[producer]
        if producer in order and order.index(producer) < order.index(consumer):
            fine = ctx.parsed.get("finetune")
            if producer == "finetune" and fine is not None and fine.regressor == "keypoints":
                yield Check(
                    "chain",
                    key,
                    False,
                    "finetune fine-tunes the keypoint regressor (finetune.regressor: keypoints) "
                    "and writes keypoint_regressor.pt, which evaluate does not read",
                )
                continue
            yield Check("chain", key, True, f"{producer} runs before {consumer}: {path}")
        elif producer in order:
            yield Check(
                "chain",
                key,
                False,
                f"{consumer} reads {producer}'s {OUTPUTS[producer]}, but {producer} runs after "
                f"it: list {producer} before {consumer} in stages",
            )
        elif path.exists():
            yield Check("chain", key, True, f"{path}, from an earlier run ({producer} not listed)")
        elif optional:
            yield Check(
                "chain", key, True, f"no {path}: H&M* builds its completer from completer_model"
            )
        else:
            yield Check(
                "chain",
                key,
                False,
                f"{producer!r}, but {producer} is not in stages and {path} does not exist: add "
                f"{producer} to stages before {consumer}, or set {key} to a file",
            )
    if not found:
        yield Check("chain", "stages", True, "no stage reads another's output")


# --- files ------------------------------------------------------------------------------


def _inputs(ctx: _Context) -> Iterator[tuple[str, str, str]]:
    """(dotted key, path or glob, kind in PRODUCED_BY) for every input the listed stages
    read from disk."""
    for name in ctx.listed:
        cfg = ctx.parsed[name]
        if name == "base":
            yield "base.model.asset", cfg.model.asset, "asset"
            if cfg.model.hamer_checkpoint:
                yield "base.model.hamer_checkpoint", cfg.model.hamer_checkpoint, "hamer_checkpoint"
            if cfg.model.init:
                yield "base.model.init", cfg.model.init, "regressor"
            yield from _data_inputs("base.data", cfg.data)
        elif name == "warmup" and cfg.init_from:
            yield "warmup.init_from", cfg.init_from, "completer"
        elif name == "finetune":
            if cfg.variant != "control" and cfg.completer not in ("", "warmup"):
                yield "finetune.completer", cfg.completer, "completer"
            if cfg.regressor == "keypoints":
                yield "finetune.keypoints.init", cfg.keypoints.init, "keypoint_regressor"
                yield (
                    "finetune.keypoints.renders.model_dir",
                    cfg.keypoints.renders.model_dir,
                    ("model_dir"),
                )
            else:
                if cfg.init != "base":
                    yield "finetune.init", cfg.init, "regressor"
                yield from _data_inputs("finetune.data", cfg.data)
        elif name == "evaluate":
            if cfg.regressor not in ("base", "finetune") and not cfg.regressor.startswith("mean:"):
                yield "evaluate.regressor", cfg.regressor, "regressor"
            for i, es in enumerate(cfg.npz):
                yield f"evaluate.npz[{i}].npz", es.npz, "hamer_npz"
                if es.image_root:
                    yield f"evaluate.npz[{i}].image_root", es.image_root, "image_root"
        elif name == "keypoints":
            yield "keypoints.data.asset", cfg.data.asset, "asset"


def _data_inputs(key: str, data) -> Iterator[tuple[str, str, str]]:
    if data.source in ("shards", "hamer"):
        kind = "hamer_shards" if data.source == "hamer" else "shards"
        for i, pattern in enumerate(data.paths):
            yield f"{key}.paths[{i}]", pattern, kind


def _find(path: str, kind: str) -> str:
    """What `path` holds, as the stage will read it; raises FileNotFoundError naming it."""
    if kind == "asset":
        from handtex.assets import load_asset

        asset = load_asset(path)  # a committed name or an .npz path
        return f"{asset.name}: {asset.num_vertices} vertices"
    if kind in ("hamer_shards", "shards"):
        from training.data.hamer_shards import expand_shard_urls
        from training.data.shards import resolve_shards

        expand = expand_shard_urls if kind == "hamer_shards" else resolve_shards
        try:
            return f"{len(expand([path]))} shard(s)"
        except FileNotFoundError as err:
            braces = "{" in path  # then the library's message names the expanded name
            raise FileNotFoundError(str(err) if braces else f"{path} matches no shard") from err
    p = Path(path)
    if kind in ("image_root", "model_dir"):
        if not p.is_dir():
            raise FileNotFoundError(f"folder {path} does not exist")
        return "folder"
    if not p.is_file():
        raise FileNotFoundError(f"{path} does not exist")
    return f"{p.stat().st_size / 2**20:.1f} MiB"


def _files(ctx: _Context) -> Iterator[Check]:
    found = False
    for key, path, kind in _inputs(ctx):
        found = True
        if not path:
            yield Check("files", key, False, f"empty; expected {PRODUCED_BY[kind]}")
            continue
        try:
            found = _find(path, kind)
        except FileNotFoundError as err:
            yield Check("files", key, False, f"{err}; {PRODUCED_BY[kind].format(path=path)}")
        except (OSError, ValueError) as err:
            yield Check("files", key, False, f"{path} is unreadable: {err}")
        else:
            yield Check("files", key, True, f"{path} ({found})")
    if not found:
        yield Check("files", "stages", True, "the listed stages read no file")


# --- device -----------------------------------------------------------------------------


def _device(ctx: _Context) -> Iterator[Check]:
    import torch

    found = False
    for name in ctx.listed:
        device = getattr(ctx.parsed[name], "device", None)
        if device is None:
            continue
        found = True
        key = f"{name}.device"
        cuda = torch.cuda.is_available()
        if device == "cpu" or (device == "auto" and not cuda):
            yield Check("device", key, True, f"{device}: the CPU")
            continue
        if not cuda:
            build = torch.version.cuda or "none: a CPU-only build"
            yield Check(
                "device",
                key,
                False,
                f"{device}: torch {torch.__version__} sees no CUDA device (its CUDA: {build})",
            )
            continue
        index = int(os.environ.get("LOCAL_RANK", "0"))
        count = torch.cuda.device_count()
        if index >= count:
            yield Check(
                "device",
                key,
                False,
                f"{device}: this process is LOCAL_RANK {index} but only {count} GPU(s) are visible",
            )
            continue
        props = torch.cuda.get_device_properties(index)
        yield Check(
            "device",
            key,
            True,
            f"{device}: cuda:{index} {props.name}, {props.total_memory / 2**30:.0f} GiB",
        )
    if not found:
        yield Check("device", "stages", True, "the listed stages pick no device (CPU)")


# --- data -------------------------------------------------------------------------------


def _timed(fn: Callable[[], str]) -> Callable[[], str]:
    def timed() -> str:
        t0 = time.perf_counter()
        what = fn()
        return f"{what} [{time.perf_counter() - t0:.1f} s]"

    return timed


def _regressor_batch(data, batch_size: int, seed: int) -> str:
    """One training batch of a regressor stage's data (`build_dataset`, uncached)."""
    from torch.utils.data import IterableDataset

    from training.data.torch_dataset import build_dataset, collate

    dataset = build_dataset(dataclasses.replace(data, cache=False), seed)
    if isinstance(dataset, IterableDataset):
        items = list(itertools.islice(iter(dataset), batch_size))
        if len(items) < batch_size:
            raise ValueError(f"the stream has {len(items)} samples, fewer than a batch")
        size = "from the stream"
    else:
        if len(dataset) == 0:
            raise ValueError("the dataset is empty")
        items = [dataset[i % len(dataset)] for i in range(batch_size)]
        size = f"of {len(dataset)} samples"
    batch = collate(items)
    shape = tuple(batch["image"].shape)
    return f"one batch of {batch_size} {data.source} crops {shape} ({size})"


def _first_sample(source: str, pattern: str) -> str:
    """The first hand of one `paths` entry (each of HaMeR's sets is downloaded on its own,
    and a batch from the whole stream would read only the first)."""
    if source == "hamer":
        from training.data.hamer_shards import HamerShards

        shards = HamerShards([pattern], min_keypoints=5)  # the stage's filter
        sample = next(iter(shards), None)
        if sample is None:
            raise ValueError(f"{len(shards.shards)} shard(s), no hand with 5 keypoints")
        return f"the first hand of {len(shards.shards)} shard(s) {sample.image.shape}"
    from training.data.shards import ShardReader

    reader = ShardReader([pattern])
    if len(reader) == 0:
        raise ValueError(f"{len(reader.paths)} shard(s) without a sample")
    return f"the first of {len(reader)} samples {reader[0].image.shape}"


def _regressor_loads(name: str, cfg) -> list[tuple[str, Callable[[], str], bool]]:
    """(key, load, needs the ones before it) for a regressor stage's data."""
    loads = [
        (f"{name}.data.paths[{i}]", _timed(lambda p=p: _first_sample(cfg.data.source, p)), False)
        for i, p in enumerate(cfg.data.paths if cfg.data.source != "synthetic" else [])
    ]
    batch = _timed(lambda: _regressor_batch(cfg.data, cfg.train.batch_size, cfg.seed))
    return [*loads, (f"{name}.data", batch, True)]


def _warmup_batch(cfg) -> str:
    """One batch drawn as the stage draws them, from a 2-view pool (the run renders its full
    pools first, ~0.1 s a view, and caches them in pool_dir)."""
    import numpy as np

    from training.texture.samples import WarmupSampler, build_pool

    d = cfg.data
    pool = build_pool(
        d.train_seed, 2, d.perturb, progress=False, preset=d.engine_preset, lit=d.sampling.draws_lit
    )
    batch = WarmupSampler(pool, d.sampling).batch(
        np.random.default_rng([cfg.seed, 0]), cfg.train.batch_size
    )
    length = batch["uv"].shape[1]
    cache = f", cached in {d.pool_dir}" if d.pool_dir else ""
    return (
        f"one batch of {cfg.train.batch_size} sample sets (L = {length}) from a 2-view pool; "
        f"the run renders {d.train_count} + {d.heldout_count} views first{cache}"
    )


def _keypoint_batch(cfg) -> str:
    import numpy as np

    from training.keypoints.data import KinematicSampler

    sampler = KinematicSampler.from_config(cfg.data)
    batch = sampler.batch(np.random.default_rng(cfg.seed), cfg.train.batch_size)
    return f"one batch of {len(batch['keypoints_2d'])} kinematic hands"


def _renders(cfg) -> str:
    from training.keypoints.renders import cache_path

    r = cfg.keypoints.renders
    path = cache_path(Path(r.folder), r.preset, r.seed, r.count, r.revision or None)
    if path.exists():
        return f"renders cached at {path}"
    return (
        f"no cache at {path} yet: the run renders {r.count} + {r.heldout_count} hands and reads "
        "them with the landmark network first (~0.1 s each)"
    )


def _evaluate_sets(cfg) -> Iterator[tuple[str, Callable[[], str]]]:
    if cfg.heldout_count > 0:

        def synthetic() -> str:
            from training.stages.evaluate import heldout_samples

            sample = next(heldout_samples(cfg.heldout_seed, 1))
            return f"synthetic held-out hand {sample.image.shape} (of {cfg.heldout_count})"

        yield "evaluate.heldout_count", _timed(synthetic)
    for i, es in enumerate(cfg.npz):

        def npz(es=es) -> str:
            from training.data.hamer_eval import HamerEvalDataset

            ds = HamerEvalDataset(es.npz, es.image_root)
            return f"{es.name or es.npz}: the first of {len(ds)} hands {ds[0].image.shape}"

        yield f"evaluate.npz[{i}]", _timed(npz)


def _data(ctx: _Context) -> Iterator[Check]:
    for name in ctx.listed:
        cfg = ctx.parsed[name]
        loads: list[tuple[str, Callable[[], str], bool]] = []
        if name in ("base", "finetune") and getattr(cfg, "regressor", "image") == "image":
            loads.extend(_regressor_loads(name, cfg))
        elif name == "finetune":
            loads.append(("finetune.keypoints.renders", lambda c=cfg: _renders(c), False))
        elif name == "warmup":
            loads.append(("warmup.data", _timed(lambda c=cfg: _warmup_batch(c)), False))
        elif name == "keypoints":
            loads.append(("keypoints.data", _timed(lambda c=cfg: _keypoint_batch(c)), False))
        elif name == "evaluate":
            loads.extend((key, load, False) for key, load in _evaluate_sets(cfg))
        failed = False
        for key, load, after in loads:
            if after and failed:  # it would only repeat the failure above
                continue
            try:
                yield Check("data", key, True, load())
            except Exception as err:  # any failure to load is the finding this check reports
                failed = True
                yield Check("data", key, False, f"{type(err).__name__}: {err}")


CHECKS: dict[str, Callable[[_Context], Iterator[Check]]] = {
    "schema": _schema,
    "chain": _chain,
    "files": _files,
    "device": _device,
    "data": _data,
}


def check_config(
    config: dict[str, Any],
    groups: tuple[str, ...] = GROUPS,
    report: Callable[[Check], None] | None = None,
) -> list[Check]:
    """Run the check `groups` (in `GROUPS` order; "schema" always runs first: the others
    read the parsed sections) over a resolved config dict; `report` gets each check as it
    is made (default: logged, failures at ERROR). Returns every check; raises
    `ConfigCheckError` at the end of the first group that has a failure."""
    unknown = set(groups) - set(GROUPS)
    if unknown:
        raise ValueError(f"unknown check groups {sorted(unknown)}; known: {GROUPS}")
    report = report or _log
    ctx = _Context(config)
    done: list[Check] = []
    for group in GROUPS:
        if group != "schema" and group not in groups:
            continue
        checks = []
        for check in CHECKS[group](ctx):
            report(check)
            checks.append(check)
        done.extend(checks)
        failed = [c for c in checks if not c.ok]
        if failed:
            raise ConfigCheckError(group, failed)
    return done


def _log(check: Check) -> None:
    log.log(logging.INFO if check.ok else logging.ERROR, "%s", check.line())
