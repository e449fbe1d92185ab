"""Reading and writing occupancy grids; every loader ends in the project's convention.

``occ[H, W]`` bool, True = obstacle. Formats:
- PNG (and other Pillow images): dark (< 128 in grey) = obstacle. Only black-and-white
  images are accepted: a grey level strictly between 32 and 223 is an error, not a guess.
- ``.npy``: bool (True = obstacle) or integers/floats that are all 0 or 1 (1 = obstacle).
- ``.npz``: the first array, or ``key``; same rule as ``.npy``.
- MovingAI ``.map``: ``type octile`` / ``height`` / ``width`` / ``map`` then rows of
  ``.`` ``G`` ``S`` (free) and ``@`` ``O`` ``T`` ``W`` (blocked).
- MovingAI ``.scen`` (``load_scenarios``): the problems that come with ``.map`` files.
- MPD ``.npz`` (the Neural A* Motion Planning Dataset, ``load_mpd``): many maps per file,
  ``arr_0`` / ``arr_4`` / ``arr_8`` = train / validation / test maps ``[n, 32, 32]`` with
  **1 = free**, 0 = obstacle; ``arr_1`` / ``arr_5`` / ``arr_9`` their one-hot goal cells.
"""

from __future__ import annotations

import dataclasses
import math
import os
from pathlib import Path

import numpy as np

_MOVINGAI_FREE = set(".GS")
_MOVINGAI_BLOCKED = set("@OTW")


class MapFormatError(ValueError):
    """A map file that cannot be read as an occupancy grid; the message names the file."""


def _check(occ: np.ndarray, path: str | os.PathLike) -> np.ndarray:
    if occ.ndim != 2 or 0 in occ.shape:
        raise MapFormatError(f"{path}: expected a 2-D grid, got shape {occ.shape}")
    if occ.all():
        raise MapFormatError(f"{path}: every cell is an obstacle")
    return occ


def _from_array(a: np.ndarray, path) -> np.ndarray:
    if a.dtype == np.bool_:
        return _check(a, path)
    if not np.issubdtype(a.dtype, np.number):
        raise MapFormatError(f"{path}: array dtype {a.dtype} is not bool or numeric")
    vals = np.unique(a)
    if not np.isin(vals, (0, 1)).all():
        raise MapFormatError(f"{path}: values must be 0/1 (1 = obstacle) or bool, found "
                             f"{vals[:6].tolist()}{'...' if len(vals) > 6 else ''}")
    return _check(a == 1, path)


def load_png(path) -> np.ndarray:
    from PIL import Image

    try:
        with Image.open(path) as im:
            grey = np.asarray(im.convert("L"), np.uint8)
    except (OSError, ValueError) as e:
        raise MapFormatError(f"{path}: not a readable image ({e})") from e
    mid = (grey > 32) & (grey < 223)
    if mid.any():
        raise MapFormatError(f"{path}: not a black-and-white map: {int(mid.sum())} pixels are "
                             "grey (32 < value < 223)")
    return _check(grey < 128, path)


def save_png(path, occ: np.ndarray) -> None:
    from PIL import Image

    Image.fromarray(np.where(occ, 0, 255).astype(np.uint8)).save(path)


def load_movingai(path) -> np.ndarray:
    try:
        lines = Path(path).read_text().splitlines()
    except UnicodeDecodeError as e:
        raise MapFormatError(f"{path}: not a text MovingAI map ({e})") from e
    head = {}
    i = 0
    while i < len(lines) and lines[i].strip().lower() != "map":
        parts = lines[i].split()
        if len(parts) == 2:
            head[parts[0].lower()] = parts[1]
        i += 1
    try:
        H, W = int(head["height"]), int(head["width"])
    except (KeyError, ValueError) as e:
        raise MapFormatError(f"{path}: MovingAI header needs 'height N' and 'width N' before "
                             "'map'") from e
    rows = [r.rstrip("\r\n") for r in lines[i + 1: i + 1 + H]]
    if len(rows) != H or any(len(r) < W for r in rows):
        raise MapFormatError(f"{path}: expected {H} rows of {W} characters after 'map'")
    occ = np.zeros((H, W), bool)
    for r, row in enumerate(rows):
        for c, ch in enumerate(row[:W]):
            if ch in _MOVINGAI_BLOCKED:
                occ[r, c] = True
            elif ch not in _MOVINGAI_FREE:
                raise MapFormatError(f"{path}: unknown MovingAI terrain {ch!r} at row {r}, "
                                     f"column {c}")
    return _check(occ, path)


def save_movingai(path, occ: np.ndarray) -> None:
    H, W = occ.shape
    body = "\n".join("".join("@" if v else "." for v in row) for row in occ)
    Path(path).write_text(f"type octile\nheight {H}\nwidth {W}\nmap\n{body}\n")


def load_map(path, key: str | None = None) -> np.ndarray:
    """Any supported map file -> ``occ[H, W]`` bool (True = obstacle)."""
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"{path}: no such map file")
    suffix = p.suffix.lower()
    if suffix == ".npy":
        try:
            return _from_array(np.load(p, allow_pickle=False), path)
        except ValueError as e:
            if isinstance(e, MapFormatError):
                raise
            raise MapFormatError(f"{path}: not a readable .npy array ({e})") from e
    if suffix == ".npz":
        try:
            with np.load(p, allow_pickle=False) as z:
                names = list(z.keys())
                if not names:
                    raise MapFormatError(f"{path}: the archive holds no array")
                if key is not None and key not in names:
                    raise MapFormatError(f"{path}: no array {key!r} (has {names})")
                return _from_array(z[key or names[0]], path)
        except (OSError, ValueError) as e:
            if isinstance(e, MapFormatError):
                raise
            raise MapFormatError(f"{path}: not a readable .npz archive ({e})") from e
    if suffix == ".map":
        return load_movingai(p)
    return load_png(p)


def save_map(path, occ: np.ndarray) -> None:
    """Write ``occ`` as .npy (bool), .map (MovingAI) or an image, by the suffix."""
    suffix = Path(path).suffix.lower()
    if suffix == ".npy":
        np.save(path, np.asarray(occ, bool))
    elif suffix == ".map":
        save_movingai(path, occ)
    else:
        save_png(path, occ)


# ---------------------------------------------------------------------------------------------
# MovingAI scenarios (movingai.com/benchmarks/formats.html): the problems beside the .map files
# ---------------------------------------------------------------------------------------------


class ScenarioFormatError(ValueError):
    """A scenario file that cannot be read; the message names the file and the line."""


@dataclasses.dataclass(frozen=True)
class Scenario:
    """One problem of a ``.scen`` file, in the project's convention: ``start`` and ``goal`` are
    ``(x, y)`` cell centres (the file's cell ``(x, y)`` plus 0.5; x along columns, y along rows
    from the top). ``octile_length`` is the file's optimal length, 8-connected without corner
    cutting: an upper bound on the any-angle optimum, a check, never the optimum itself.
    ``width`` and ``height`` are the map's, as the file states them (None in version 0)."""

    map: str  # the map file as the scenario names it (may include a folder)
    bucket: int
    start: tuple[float, float]
    goal: tuple[float, float]
    octile_length: float
    width: int | None
    height: int | None
    line: int  # 1-based line in the file, for messages


def load_scenarios(path) -> list[Scenario]:
    """Every problem of a MovingAI ``.scen`` file: ``version 1`` (bucket, map, width, height,
    start x, start y, goal x, goal y, optimal length; tab-separated) or the headerless
    version 0 (no width and height). Raises ScenarioFormatError naming the file and line of
    an unknown version, a line with the wrong number of fields, a field that is not a number
    where one is due, a negative coordinate, a start or goal outside the stated size, or a
    negative or non-finite length."""
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"{path}: no such scenario file")
    try:
        lines = p.read_text().splitlines()
    except UnicodeDecodeError as e:
        raise ScenarioFormatError(f"{path}: not a text scenario file ({e})") from e
    first = next((i for i, ln in enumerate(lines) if ln.strip()), None)
    if first is None:
        return []
    head = lines[first].split()
    if head[0].lower() == "version":
        if len(head) != 2 or head[1] not in ("0", "0.0", "1", "1.0"):
            raise ScenarioFormatError(f"{path}:{first + 1}: unknown scenario version "
                                      f"{lines[first].strip()!r} (versions 0 and 1 are read)")
        version, body = int(float(head[1])), first + 1
    else:
        version, body = 0, first
    n_fields = 9 if version == 1 else 7
    out = []
    for i in range(body, len(lines)):
        text = lines[i].rstrip("\r\n")
        if not text.strip():
            continue
        f = text.split("\t") if "\t" in text else text.split()
        f = [x.strip() for x in f]
        where = f"{path}:{i + 1}"
        if len(f) != n_fields:
            raise ScenarioFormatError(f"{where}: {len(f)} fields, a version {version} line has "
                                      f"{n_fields} (bucket, map, "
                                      + ("width, height, " if version == 1 else "")
                                      + "start x, start y, goal x, goal y, optimal length)")
        ints = f[2:-1]
        try:
            bucket, nums, length = int(f[0]), [int(x) for x in ints], float(f[-1])
        except ValueError:
            raise ScenarioFormatError(
                f"{where}: bucket, sizes and coordinates must be integers and the length a "
                f"number: {text.strip()!r}") from None
        w, h = (nums[0], nums[1]) if version == 1 else (None, None)
        sx, sy, gx, gy = nums[-4:]
        if w is not None and (w < 1 or h < 1):
            raise ScenarioFormatError(f"{where}: map size {w} x {h} must be positive")
        for name, x, y in (("start", sx, sy), ("goal", gx, gy)):
            if x < 0 or y < 0 or (w is not None and (x >= w or y >= h)):
                raise ScenarioFormatError(f"{where}: {name} cell ({x}, {y}) is outside the "
                                          + (f"{w} x {h} map" if w is not None else "map"))
        if not (math.isfinite(length) and length >= 0):
            raise ScenarioFormatError(f"{where}: optimal length {f[-1]!r} must be a finite "
                                      "number >= 0")
        out.append(Scenario(map=f[1], bucket=bucket, start=(sx + 0.5, sy + 0.5),
                            goal=(gx + 0.5, gy + 0.5), octile_length=length, width=w,
                            height=h, line=i + 1))
    return out


def save_scenarios(path, scenarios: list[Scenario]) -> None:
    """Write ``scenarios`` as a version 1 ``.scen`` file (cells: the centres minus 0.5)."""
    rows = ["version 1"]
    for sc in scenarios:
        if sc.width is None:
            raise ValueError(f"scenario of line {sc.line}: version 1 needs the map's size")
        cells = [int(math.floor(v)) for v in (*sc.start, *sc.goal)]
        rows.append("\t".join(map(str, (sc.bucket, sc.map, sc.width, sc.height, *cells,
                                         f"{sc.octile_length:.8f}"))))
    Path(path).write_text("\n".join(rows) + "\n")


def check_scenario(occ: np.ndarray, sc: Scenario, path) -> None:
    """Raises ScenarioFormatError naming the file and line when the map does not have the size
    the scenario states or its start or goal cell is blocked."""
    H, W = occ.shape
    where = f"{path}:{sc.line}"
    if sc.width is not None and (sc.height, sc.width) != (H, W):
        raise ScenarioFormatError(f"{where}: the scenario says {sc.map} is {sc.width} x "
                                  f"{sc.height}, the map is {W} x {H}")
    for name, (x, y) in (("start", sc.start), ("goal", sc.goal)):
        c, r = int(math.floor(x)), int(math.floor(y))
        if not (0 <= c < W and 0 <= r < H):
            raise ScenarioFormatError(f"{where}: {name} cell ({c}, {r}) is outside {sc.map} "
                                      f"({W} x {H})")
        if occ[r, c]:
            raise ScenarioFormatError(f"{where}: {name} cell ({c}, {r}) is blocked in {sc.map}")


# ---------------------------------------------------------------------------------------------
# MPD (Motion Planning Dataset, Neural A*): several instances per .npz, 1 = free there
# ---------------------------------------------------------------------------------------------

MPD_SPLITS = {"train": 0, "validation": 4, "test": 8}  # index of the split's map array


def _mpd_array(path, split: str, offset: int) -> np.ndarray:
    """Array ``arr_{MPD_SPLITS[split] + offset}`` of the MPD file (0 = maps, 1 = goals)."""
    if split not in MPD_SPLITS:
        raise ValueError(f"split must be one of {sorted(MPD_SPLITS)}, got {split!r}")
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"{path}: no such MPD file")
    name = f"arr_{MPD_SPLITS[split] + offset}"
    try:
        z = np.load(p, allow_pickle=False)
        if not isinstance(z, np.lib.npyio.NpzFile):  # a bare .npy array: one map, not MPD
            raise MapFormatError(f"{path}: not an MPD file: a single array, not an .npz archive")
        with z:
            if name not in z:
                raise MapFormatError(f"{path}: not an MPD file: no array {name!r} for the "
                                     f"{split} split (has {sorted(z.keys())[:12]})")
            return z[name]
    except (OSError, ValueError) as e:
        if isinstance(e, MapFormatError):
            raise
        raise MapFormatError(f"{path}: not a readable .npz archive ({e})") from e


def load_mpd(path, split: str = "test") -> np.ndarray:
    """The maps of one split of an MPD ``.npz``: bool ``[n, H, W]`` (32 x 32 in the published
    files), True = obstacle (MPD stores 1 = free, 0 = obstacle). ``split`` is ``"train"``,
    ``"validation"`` or ``"test"``. Raises MapFormatError naming the file for a missing array,
    a wrong shape, values other than 0/1, or a map with no free cell."""
    a = _mpd_array(path, split, 0)
    if a.ndim != 3 or 0 in a.shape:
        raise MapFormatError(f"{path}: MPD {split} maps must have shape (n, H, W), got {a.shape}")
    if not np.issubdtype(a.dtype, np.number) and a.dtype != np.bool_:
        raise MapFormatError(f"{path}: MPD {split} maps have dtype {a.dtype}, expected 0/1 numbers")
    vals = np.unique(a)
    if not np.isin(vals, (0, 1)).all():
        raise MapFormatError(f"{path}: MPD {split} maps must hold 0 (obstacle) and 1 (free) only, "
                             f"found {vals[:6].tolist()}{'...' if len(vals) > 6 else ''}")
    occ = a == 0
    full = occ.reshape(occ.shape[0], -1).all(axis=1)
    if full.any():
        raise MapFormatError(f"{path}: MPD {split} map {int(np.argmax(full))} has no free cell")
    return occ


def load_mpd_goals(path, split: str = "test") -> np.ndarray:
    """The goal of every instance of one split of an MPD ``.npz``: float64 ``[n, 2]``, the
    centre ``(x, y) = (c + 0.5, r + 0.5)`` of the one-hot goal cell. Raises MapFormatError
    naming the file if the one-hot array is missing, has the wrong shape, does not match the
    maps in number and size, is not exactly one-hot, or puts a goal on an obstacle."""
    occ = load_mpd(path, split)
    a = _mpd_array(path, split, 1)
    n, H, W = occ.shape
    if a.shape not in ((n, 1, H, W), (n, H, W)):
        raise MapFormatError(f"{path}: MPD {split} goals must have shape ({n}, 1, {H}, {W}) to "
                             f"match the maps, got {a.shape}")
    flat = a.reshape(n, H * W)
    if not np.issubdtype(flat.dtype, np.number) or not np.isin(np.unique(flat), (0, 1)).all():
        raise MapFormatError(f"{path}: MPD {split} goals must be one-hot 0/1 maps")
    count = flat.sum(axis=1)
    if not (count == 1).all():
        i = int(np.argmax(count != 1))
        raise MapFormatError(f"{path}: MPD {split} goal map {i} marks {int(count[i])} cells, "
                             "expected exactly one")
    idx = flat.argmax(axis=1)
    r, c = idx // W, idx % W
    blocked = occ[np.arange(n), r, c]
    if blocked.any():
        i = int(np.argmax(blocked))
        raise MapFormatError(f"{path}: MPD {split} goal {i} (row {r[i]}, column {c[i]}) lies "
                             "on an obstacle")
    return np.stack([c + 0.5, r + 0.5], axis=1).astype(np.float64)


def load_heuristic(path: str | os.PathLike) -> np.ndarray:
    """A heuristic from a file (``rgm-jax plan --heuristic``): a 2-D ``.npy`` array, or any
    image as its grey level in [0, 1]; float32 ``[H, W]`` at any resolution."""
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"{path}: no such heuristic file")
    if p.suffix.lower() == ".npy":
        h = np.load(p, allow_pickle=False)
    else:
        from PIL import Image

        with Image.open(p) as im:
            h = np.asarray(im.convert("L"), np.float32) / 255.0
    if h.ndim != 2:
        raise MapFormatError(f"{path}: a heuristic must be 2-D [H, W], got {h.shape}")
    return h.astype(np.float32)
