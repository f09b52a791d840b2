"""Shards of `HandSample`s: plain tar files of one `.npz` per sample.

A shard is `shard-000123.tar` holding `<name>.npz` members written with
`np.savez_compressed` (no pickles: readers load with `allow_pickle=False`).
Float textures in [0, 1] are stored as uint8 (`quantize_texture`); the synthetic
engine draws its textures on that grid already, so a sample read back is
identical to the one generated. The reader indexes members once and then reads
any sample at random without unpacking the tar.
"""

from __future__ import annotations

import io
import logging
import tarfile
from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np

from training.data.sample import HandSample

log = logging.getLogger(__name__)

UINT8_FIELDS = ("texture",)


def quantize_texture(texture: np.ndarray) -> np.ndarray:
    """Float texture in [0, 1] -> uint8."""
    return (np.clip(texture, 0.0, 1.0) * 255.0).round().astype(np.uint8)


def dequantize_texture(texture: np.ndarray) -> np.ndarray:
    """uint8 -> float32 in [0, 1]; `dequantize_texture(quantize_texture(x))` is x on the grid."""
    return texture.astype(np.float32) / np.float32(255.0)


def encode_sample(sample: HandSample) -> bytes:
    arrays = sample.arrays()
    for k in UINT8_FIELDS:
        if k in arrays:
            arrays[k] = quantize_texture(arrays[k])
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    return buf.getvalue()


def decode_sample(data: bytes) -> HandSample:
    with np.load(io.BytesIO(data), allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    for k in UINT8_FIELDS:
        if k in arrays:
            arrays[k] = dequantize_texture(arrays[k])
    return HandSample.from_arrays(arrays)


class ShardWriter:
    """Write samples into numbered shards of at most `samples_per_shard` each.

    Use as a context manager; `paths` lists the shards written.
    """

    def __init__(self, out_dir: str | Path, samples_per_shard: int = 1000, prefix: str = "shard"):
        self.out_dir = Path(out_dir)
        self.out_dir.mkdir(parents=True, exist_ok=True)
        self.samples_per_shard = samples_per_shard
        self.prefix = prefix
        self.paths: list[Path] = []
        self._tar: tarfile.TarFile | None = None
        self._count = 0

    def write(self, sample: HandSample) -> None:
        if self._tar is None or self._count == self.samples_per_shard:
            self._open_next()
        data = encode_sample(sample)
        info = tarfile.TarInfo(name=sample.name.replace("/", "_") + ".npz")
        info.size = len(data)
        info.mtime = 0  # reproducible shards: no timestamps
        self._tar.addfile(info, io.BytesIO(data))
        self._count += 1

    def _open_next(self) -> None:
        self.close()
        path = self.out_dir / f"{self.prefix}-{len(self.paths):06d}.tar"
        self._tar = tarfile.open(path, "w", format=tarfile.USTAR_FORMAT)
        self.paths.append(path)
        self._count = 0

    def close(self) -> None:
        if self._tar is not None:
            self._tar.close()
            self._tar = None

    def __enter__(self) -> ShardWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class ShardReader(Sequence):
    """Random access to the samples of one or more shards (paths, a folder, or a glob)."""

    def __init__(self, source: str | Path | Sequence[str | Path]):
        self.paths = resolve_shards(source)
        self._index: list[tuple[Path, int, int, str]] = []  # path, offset, size, member
        for path in self.paths:
            with tarfile.open(path, "r") as tar:
                for m in tar:
                    if m.isfile() and m.name.endswith(".npz"):
                        self._index.append((path, m.offset_data, m.size, m.name))

    def __len__(self) -> int:
        return len(self._index)

    def __getitem__(self, i: int) -> HandSample:
        path, offset, size, name = self._index[i]
        with open(path, "rb") as fh:
            fh.seek(offset)
            data = fh.read(size)
        try:
            return decode_sample(data)
        except (ValueError, KeyError, OSError) as exc:
            raise ValueError(f"{path}:{name}: not a HandSample npz ({exc})") from exc

    def __iter__(self) -> Iterator[HandSample]:
        for i in range(len(self)):
            yield self[i]


def resolve_shards(source: str | Path | Sequence[str | Path]) -> list[Path]:
    """A folder (its `*.tar`), a glob pattern, one path, or a list of those -> shard paths."""
    if isinstance(source, (str, Path)):
        source = [source]
    out: list[Path] = []
    for s in source:
        p = Path(s)
        if p.is_dir():
            out += sorted(p.glob("*.tar"))
        elif any(c in str(s) for c in "*?["):
            out += sorted(Path(p.anchor or ".").glob(str(p.relative_to(p.anchor or "."))))
        elif p.exists():
            out.append(p)
        else:
            raise FileNotFoundError(f"shard not found: {p}")
    if not out:
        raise FileNotFoundError(f"no shards found in {list(map(str, source))}")
    return out
