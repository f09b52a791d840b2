"""Learn the fit's corrections of the landmark network (`handtex.fit_correction`) on renders.

`python -m training.keypoints.fit_correction` renders `--count` full photos of the synthetic
engine (its default, realistic configuration; seed `--seed`, which neither `bench fit
--renders` nor `bench realism` scores), every other one mirrored into a left hand, reads each
with the front end's given-box path (`HandFrontEnd.landmarks_in_box`, default settings, the
true keypoints' box), and learns:

- the joint-definition offsets (21, 3), bone frames: per keypoint, the offset o minimising
  sum |(read - truth) - J R o|^2 / box^2 over the right-hand renders the network reads well
  (PCK@0.10 >= `WELL_READ_PCK`), J the projection's Jacobian at the true point, R the posed
  frame of the keypoint's bone (`handtex.fit.keypoint_bone_frames`) from the render's pose;
- the world-landmark correction: ridge regression, in the rest palm's frame and right-hand
  space, from the crops' fused world landmarks to the true keypoints (our asset's
  definitions), centred; the ridge strength is chosen on the last `--validation` share of the
  renders, then the map is refitted on all of them. With `--screen-depth` (the default since
  2026-12-24) each crop's world depth is first blended with its image landmarks' relative
  depth (`handtex.fit_correction.blend_screen_depth`), as the service then does.

The readings are cached (`--cache`, an .npz; the crops' image landmarks since 2026-12-24, so
an older cache is refused with what to do) so the learning can be rerun without rendering.
Writes `--output` (default models/fit_correction.npz) with its provenance and figures.
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

import numpy as np

log = logging.getLogger(__name__)

SEED = 3_000_031  # renders of no other stage or benchmark (bench fit --renders: 3_000_029)
WELL_READ_PCK = 0.8
RIDGE = (1e-8, 1e-7, 1e-6, 1e-5, 1e-4, 1e-3, 1e-2)
READ_FIELDS = (
    "keypoints_2d",
    "keypoints_3d",
    "intrinsics",
    "box",
    "right",
    "global_orient",
    "hand_pose",
    "betas",
    "lm_keypoints",
    "crop_world",
    "crop_presence",
    "presence",
    "lm_right",
    "crop_landmarks",
)


def read_renders(
    seed: int, count: int, model_dir: Path, synth_config=None
) -> dict[str, np.ndarray]:
    """Render and read `count` photos (see the module docstring): arrays over renders.
    synth_config: the engine's `SynthConfig` (None: its default)."""
    from tqdm import tqdm

    from handtex.frontend.pipeline import HandFrontEnd
    from handtex.runtime.models import load_models
    from training.keypoints.renders import full_renders

    models = load_models(model_dir, threads=1)
    frontend = HandFrontEnd(models.frontend.palm, models.frontend.landmarks)
    rows = {k: [] for k in READ_FIELDS}
    renders = full_renders(seed, count, synth_config)
    for r in tqdm(renders, total=count, desc=f"renders seed {seed}"):
        hand = frontend.landmarks_in_box(r.image, r.box)
        for k, v in (
            ("keypoints_2d", r.keypoints_2d),
            ("keypoints_3d", r.keypoints_3d),
            ("intrinsics", r.intrinsics),
            ("box", r.box),
            ("right", r.side == "right"),
            ("global_orient", r.global_orient),
            ("hand_pose", r.hand_pose),
            ("betas", r.betas),
            ("lm_keypoints", hand.keypoints),
            ("crop_world", hand.crop_world),
            ("crop_presence", hand.crop_presence),
            ("presence", hand.presence),
            ("lm_right", hand.side == "right"),
            ("crop_landmarks", hand.crop_landmarks),
        ):
            rows[k].append(v)
    return {k: np.stack([np.asarray(x) for x in v]) for k, v in rows.items()}


def definition_offsets(reads: dict[str, np.ndarray], asset) -> tuple[np.ndarray, int]:
    """(21, 3) metres in bone frames, and how many renders measured them (see the module
    docstring)."""
    from handtex.fit import keypoint_bone_frames
    from handtex.hand_layer import forward

    frames = keypoint_bone_frames(asset.parents)
    rows = [[] for _ in range(21)]
    rhs = [[] for _ in range(21)]
    used = 0
    for i in np.flatnonzero(reads["right"]):
        truth2d, read = reads["keypoints_2d"][i], reads["lm_keypoints"][i]
        box = reads["box"][i]
        norm = float(np.max(box[2:] - box[:2]))
        if (np.linalg.norm(read - truth2d, axis=1) / norm < 0.1).mean() < WELL_READ_PCK:
            continue
        used += 1
        out = forward(
            asset,
            reads["global_orient"][i],
            reads["hand_pose"][i].reshape(15, 3),
            reads["betas"][i],
            skin=False,
        )
        rot = out.transforms[frames, :3, :3]
        k = reads["intrinsics"][i]
        for kp in range(21):
            x, y, z = reads["keypoints_3d"][i, kp]
            jac = np.array(
                [[k[0, 0] / z, 0.0, -k[0, 0] * x / z**2], [0.0, k[1, 1] / z, -k[1, 1] * y / z**2]]
            )
            rows[kp].append(jac @ rot[kp] / norm)
            rhs[kp].append((read[kp] - truth2d[kp]) / norm)
    if used < 5:
        raise SystemExit(f"only {used} well-read right-hand renders: raise --count")
    offsets = np.stack(
        [
            np.linalg.lstsq(np.concatenate(rows[kp]), np.concatenate(rhs[kp]), rcond=None)[0]
            for kp in range(21)
        ]
    )
    return offsets, used


def world_pairs(
    reads: dict[str, np.ndarray], template: np.ndarray, screen_depth: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """(N, 63) fused world landmarks (`FitCorrection.fused_world`, with the image landmarks'
    depth blended in when `screen_depth`) and (N, 63) true keypoints, both centred,
    right-hand space, in the palm frame of the fused landmarks."""
    from handtex.fit_correction import FitCorrection, palm_frame
    from handtex.mirror import mirror_points

    inputs = FitCorrection(screen_depth=screen_depth)
    xs, ys = [], []
    for i in range(len(reads["box"])):
        w = inputs.fused_world(
            crop_world=reads["crop_world"][i],
            crop_landmarks=reads["crop_landmarks"][i],
            crop_presence=reads["crop_presence"][i],
        )
        t = reads["keypoints_3d"][i] - reads["keypoints_3d"][i].mean(0)
        if not reads["right"][i]:
            w, t = mirror_points(w), mirror_points(t)
        rot = palm_frame(w, template)
        xs.append((w @ rot).reshape(-1))
        ys.append((t @ rot).reshape(-1))
    return np.stack(xs), np.stack(ys)


def ridge(x: np.ndarray, y: np.ndarray, strength: float) -> np.ndarray:
    """(64, 63) A minimising |[x, 1] A - (y - x)|^2 + strength * N * |A|^2 (bias included)."""
    xa = np.concatenate([x, np.ones((len(x), 1))], 1)
    return np.linalg.solve(xa.T @ xa + strength * len(x) * np.eye(xa.shape[1]), xa.T @ (y - x))


def pa_error_mm(x: np.ndarray, y: np.ndarray) -> float:
    """Mean PA-MPJPE (mm) between (N, 63) landmark sets."""
    from handtex.pose_metrics import pa_mpjpe

    return float(1000.0 * pa_mpjpe(x.reshape(-1, 21, 3), y.reshape(-1, 21, 3)).mean())


def learn(
    reads: dict[str, np.ndarray], asset, validation: float = 0.2, screen_depth: bool = True
) -> tuple:
    """(FitCorrection, figures) from the readings; `screen_depth`: the world landmarks'
    depth blended with the image landmarks' (`handtex.fit_correction.blend_screen_depth`)
    before fusing, here and in the service."""
    from handtex.fit_correction import PALM_KEYPOINTS, FitCorrection
    from handtex.hand_layer import forward

    offsets, used = definition_offsets(reads, asset)
    rest = forward(asset, np.eye(3), np.zeros((15, 3)), None, skin=False).keypoints
    template = rest[list(PALM_KEYPOINTS)] - rest[list(PALM_KEYPOINTS)].mean(0)
    x, y = world_pairs(reads, template, screen_depth)
    cut = int(round(len(x) * (1.0 - validation)))
    scores = {}
    for strength in RIDGE:
        a = ridge(x[:cut], y[:cut], strength)
        fixed = x[cut:] + np.concatenate([x[cut:], np.ones((len(x) - cut, 1))], 1) @ a
        scores[strength] = pa_error_mm(fixed, y[cut:])
    best = min(scores, key=scores.get)
    figures = {
        "renders": len(x),
        "offset_renders": used,
        "offsets_norm_mm": np.round(1000 * np.linalg.norm(offsets, axis=1), 1).tolist(),
        "validation_renders": len(x) - cut,
        "validation_pa_mpjpe_mm_fused": round(pa_error_mm(x[cut:], y[cut:]), 2),
        "validation_pa_mpjpe_mm_by_ridge": {str(k): round(v, 2) for k, v in scores.items()},
        "ridge": best,
    }
    correction = FitCorrection(
        definition_offsets=offsets,
        world_matrix=ridge(x, y, best),
        palm_template=template,
        screen_depth=screen_depth,
        info={"asset_sha256": asset.sha256, **figures},
    )
    return correction, figures


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument("--count", type=int, default=800, help="renders")
    parser.add_argument("--seed", type=int, default=SEED, help="engine seed of the renders")
    parser.add_argument("--model-dir", type=Path, default=Path("models"))
    parser.add_argument(
        "--preset",
        default=None,
        help="engine preset of the renders (training.synth.presets, e.g. +straight_fingers); "
        "default: the engine's default configuration",
    )
    parser.add_argument("--cache", type=Path, default=None, help="readings .npz (made once)")
    parser.add_argument("--validation", type=float, default=0.2, help="share to choose ridge")
    parser.add_argument(
        "--screen-depth",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="blend the image landmarks' relative depth into the world landmarks' before "
        "fusing (handtex.fit_correction.blend_screen_depth); --no-screen-depth: the world "
        "landmarks alone, as before 2026-12-24",
    )
    parser.add_argument("--output", type=Path, default=Path("models/fit_correction.npz"))
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    from handtex.assets import load_asset
    from handtex.command_line import reproducing_command
    from training.synth.presets import preset

    try:
        config = preset(args.preset, count=args.count)
    except KeyError as err:
        parser.error(str(err))
    tag = "" if args.preset is None else "_" + args.preset.lstrip("+")
    cache = args.cache or Path(f"runs/fit_correction/reads_s{args.seed}_n{args.count}{tag}.npz")
    if cache.is_file():
        with np.load(cache) as z:
            missing = [k for k in READ_FIELDS if k not in z.files]
            if missing:
                raise SystemExit(
                    f"{cache} lacks {', '.join(missing)} (made by an older version): delete it "
                    "to read the renders again, or name another --cache"
                )
            reads = {k: z[k] for k in READ_FIELDS}
    else:
        reads = read_renders(args.seed, args.count, args.model_dir, config)
        cache.parent.mkdir(parents=True, exist_ok=True)
        np.savez(cache, **reads)
    correction, figures = learn(reads, load_asset(), args.validation, args.screen_depth)
    correction.info.update(
        {
            "data": f"synthetic engine renders ({args.preset or 'default'} configuration), "
            f"seed {args.seed}, {args.count} full photos, half mirrored into left hands",
            "command": reproducing_command(
                "python -m training.keypoints.fit_correction", parser, args, ("count", "seed")
            ),
        }
    )
    args.output.parent.mkdir(parents=True, exist_ok=True)
    correction.save(args.output)
    log.info("wrote %s: %s", args.output, figures)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
