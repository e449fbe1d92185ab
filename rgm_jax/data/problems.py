"""Planning problems on a map: a start and a goal, sampled from a key or given by hand.

Conventions (docs/ARCHITECTURE.md): ``occ[H, W]`` bool, True = obstacle; points ``(x, y)``
float64 in cell units. A point is *free* under the planner's rule (``planner.batch``): it lies
in ``[0, W) x [0, H)`` and the cell ``(floor(y), floor(x))`` is free.

Start and goal must lie in the same 4-connected component of free cells. That is the notion
of "reachable" the planner can use: two diagonal free cells that touch only at a corner are
joined in exact geometry (a pinch is free) but not for the planner, whose segment checker
widens obstacles by ``geometry.SEGMENT_TOL``, and a sampling planner would never draw a path
through a single point anyway.

Sampled points are exact cell centres ``(c + 0.5, r + 0.5)``.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
from scipy import ndimage

from rgm_jax import geometry

MPD_PERCENTILES = (0.55, 0.70, 0.85, 1.0)  # Neural A*'s start bands: 55-70, 70-85, 85-100 %


@dataclasses.dataclass(frozen=True)
class ProblemConfig:
    """How start and goal are sampled.

    ``min_dist_frac``: least Euclidean distance between start and goal, as a fraction of the
    map's shorter side (0.5 on a 64 x 64 map: 32 cells). ``max_tries``: start cells tried before
    giving up on a map.
    """

    min_dist_frac: float = 0.5
    max_tries: int = 200
    trap_start_prob: float = 0.5  # bug-trap maps: share of problems that start inside a trap

    def __post_init__(self) -> None:
        if not (0.0 <= self.min_dist_frac <= math.sqrt(2.0)):
            raise ValueError(f"min_dist_frac must be in [0, sqrt(2)], got {self.min_dist_frac}")
        if self.max_tries < 1:
            raise ValueError(f"max_tries must be >= 1, got {self.max_tries}")


def _rng(key: jax.Array) -> np.random.Generator:
    key = jnp.asarray(key)
    if not jnp.issubdtype(key.dtype, jax.dtypes.prng_key) or key.shape != ():
        raise ValueError("key must be one typed PRNG key from jax.random.key / jax.random.split, "
                         f"got dtype {key.dtype}, shape {key.shape}")
    return np.random.default_rng(np.asarray(jax.random.key_data(key), np.uint32).ravel().tolist())


def _grid(occ: np.ndarray) -> np.ndarray:
    occ = np.asarray(occ)
    if occ.ndim != 2 or 0 in occ.shape:
        raise ValueError(f"occ must be a non-empty 2-D grid [H, W], got shape {occ.shape}")
    if occ.dtype != np.bool_:
        raise ValueError(f"occ must be bool (True = obstacle), got dtype {occ.dtype}")
    return occ


def _describe(occ: np.ndarray, name: str | None) -> str:
    H, W = occ.shape
    what = f"{H} x {W} map with {100 * occ.mean():.0f} % obstacles"
    return f"{name} ({what})" if name else what


def components(occ_HxW: np.ndarray) -> np.ndarray:
    """4-connected components of the free cells: int ``[H, W]``, 0 on obstacles, 1.. on free
    cells (the same label = mutually reachable for the planner)."""
    return ndimage.label(~_grid(occ_HxW))[0]


def _centres(cells_Nx2: np.ndarray) -> np.ndarray:
    """Cell centres ``(x, y)`` float64 ``[N, 2]`` of cells ``(r, c)`` int ``[N, 2]``."""
    return np.stack([cells_Nx2[:, 1] + 0.5, cells_Nx2[:, 0] + 0.5], axis=1).astype(np.float64)


def _sample(
    occ: np.ndarray, labels: np.ndarray, rng: np.random.Generator, cfg: ProblemConfig,
    name: str | None, inside: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    H, W = occ.shape
    free = np.argwhere(labels > 0)  # [F, 2] (r, c)
    if free.shape[0] < 2:
        raise ValueError(f"{_describe(occ, name)}: fewer than two free cells, no problem to pose")
    d_min = cfg.min_dist_frac * min(H, W)
    lab = labels[free[:, 0], free[:, 1]]
    xy = _centres(free)
    pool = np.arange(free.shape[0])
    if inside is not None:  # the start must come from these cells (when any is free)
        pool = np.nonzero(inside[free[:, 0], free[:, 1]])[0]
        if pool.size == 0:
            pool, inside = np.arange(free.shape[0]), None
    for _ in range(cfg.max_tries):
        i = int(pool[rng.integers(pool.size)])
        ok = (lab == lab[i]) & (np.hypot(*(xy - xy[i]).T) >= d_min)
        ok[i] = False  # d_min = 0 must still give two distinct cells
        cand = np.nonzero(ok)[0]
        if cand.size == 0:
            continue  # a small or cramped component: try another start
        j = int(cand[rng.integers(cand.size)])
        if inside is None and rng.random() < 0.5:  # swapping makes the pair symmetric
            i, j = j, i
        return xy[i].copy(), xy[j].copy()
    raise ValueError(
        f"{_describe(occ, name)}: no start/goal pair in one component at least {d_min:.1f} cells "
        f"apart after {cfg.max_tries} tries (map too cluttered, or lower min_dist_frac)"
    )


def sample_problem(
    occ_HxW: np.ndarray, key: jax.Array, cfg: ProblemConfig = ProblemConfig(),
    name: str | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """One start and goal on ``occ_HxW`` (bool ``[H, W]``), deterministic from ``key``.

    Returns ``(start_xy, goal_xy)``, float64 ``[2]`` each: centres of two free cells in the
    same 4-connected component, at least ``cfg.min_dist_frac * min(H, W)`` apart (Euclidean).
    The start cell is uniform over the free cells, the goal uniform over the cells that qualify
    for it, and the pair is swapped with probability 1/2. Raises ValueError, naming the map
    (``name`` if given), if ``cfg.max_tries`` start cells find no partner.
    """
    occ = _grid(occ_HxW)
    return _sample(occ, components(occ), _rng(key), cfg, name)


def sample_problems(
    occ_HxW: np.ndarray, key: jax.Array, n: int, cfg: ProblemConfig = ProblemConfig(),
    name: str | None = None, inside: np.ndarray | None = None, inside_prob: float = 1.0,
) -> tuple[np.ndarray, np.ndarray]:
    """``n`` problems on one map, problem i from ``jax.random.split(key, n)[i]`` (so problem i
    equals ``sample_problem(occ, split[i], cfg)``): ``starts [n, 2]``, ``goals [n, 2]``.

    With ``inside`` (bool ``[H, W]``, e.g. ``maps.trap_interior``), each problem's start is
    drawn from those cells with probability ``inside_prob`` (and the pair is not swapped)."""
    occ = _grid(occ_HxW)
    labels = components(occ)
    starts = np.zeros((n, 2))
    goals = np.zeros((n, 2))
    for i, k in enumerate(jax.random.split(key, n)):
        rng = _rng(k)
        use = inside is not None and rng.random() < inside_prob
        starts[i], goals[i] = _sample(occ, labels, rng, cfg, name, inside if use else None)
    return starts, goals


def _hand_point(occ: np.ndarray, p, what: str) -> tuple[np.ndarray, tuple[int, int]]:
    H, W = occ.shape
    try:
        a = np.asarray(p, dtype=np.float64)
    except (TypeError, ValueError):
        a = None
    if a is None or a.shape != (2,) or not np.all(np.isfinite(a)):
        raise ValueError(f"{what} must be a finite (x, y) pair, got {p!r}")
    if not (0.0 <= a[0] < W and 0.0 <= a[1] < H):
        raise ValueError(f"{what}={a.tolist()} lies outside the map [0, {W}) x [0, {H})")
    r, c = int(a[1]), int(a[0])
    if occ[r, c]:
        raise ValueError(f"{what}={a.tolist()} lies in an obstacle cell (row {r}, column {c})")
    return a, (r, c)


def make_problem(occ_HxW: np.ndarray, start, goal) -> tuple[np.ndarray, np.ndarray]:
    """A hand-given problem, checked: ``(start_xy, goal_xy)`` float64 ``[2]`` each.

    ``start`` and ``goal`` are ``(x, y)`` pairs (any points, not only cell centres). Raises
    ValueError if either is not a finite pair, lies outside ``[0, W) x [0, H)`` or in an
    obstacle cell, if they are the same point, or if they lie in different 4-connected free
    components (no path the planner could find).
    """
    occ = _grid(occ_HxW)
    s, rc_s = _hand_point(occ, start, "start")
    g, rc_g = _hand_point(occ, goal, "goal")
    if np.array_equal(s, g):
        raise ValueError(f"start={s.tolist()} equals goal: nothing to plan")
    labels = components(occ)
    if labels[rc_s] != labels[rc_g]:
        raise ValueError(f"start={s.tolist()} and goal={g.tolist()} lie in different free "
                         "components: no collision-free path joins them")
    return s, g


def mpd_problems(
    occ_Nx32x32: np.ndarray, goals_Nx2: np.ndarray, key: jax.Array
) -> tuple[np.ndarray, np.ndarray]:
    """Starts for MPD instances, drawn the way Neural A* draws them, deterministic from ``key``.

    ``occ_Nx32x32`` bool ``[N, H, W]`` (``mapio.load_mpd``), ``goals_Nx2`` float ``[N, 2]``
    (``mapio.load_mpd_goals``). For instance i: the geodesic distance from its goal to every
    free cell centre (``geometry.distance_field``) over the cells in the goal's 4-connected
    component (the goal's own cell left out); one of the bands 55-70, 70-85, 85-100 %
    (percentiles of those distances) is picked uniformly, then a cell uniformly inside it.
    Instance i uses ``jax.random.split(key, N)[i]``. Returns ``(starts [N, 2], goals [N, 2])``
    float64, cell centres. Raises ValueError naming the instance if its goal is blocked or
    has no free cell joined to it.
    """
    occ = np.asarray(occ_Nx32x32)
    if occ.ndim != 3 or occ.dtype != np.bool_:
        raise ValueError(f"occ_Nx32x32 must be bool [N, H, W], got {occ.dtype} {occ.shape}")
    goals = np.asarray(goals_Nx2, dtype=np.float64)
    N = occ.shape[0]
    if goals.shape != (N, 2):
        raise ValueError(f"goals_Nx2 must have shape ({N}, 2), got {goals.shape}")
    starts = np.zeros((N, 2))
    out_goals = np.zeros((N, 2))
    for i, k in enumerate(jax.random.split(key, N)):
        try:
            g, rc = _hand_point(occ[i], goals[i], "goal")
        except ValueError as e:
            raise ValueError(f"MPD instance {i}: {e}") from e
        labels = components(occ[i])
        dist = geometry.distance_field(occ[i], g)
        same = (labels == labels[rc]) & np.isfinite(dist)
        same[rc] = False
        if not same.any():
            raise ValueError(f"MPD instance {i}: the goal cell {rc} has no free cell joined to it")
        d = dist[same]
        th = np.percentile(d, 100.0 * np.asarray(MPD_PERCENTILES))
        rng = _rng(k)
        band = int(rng.integers(len(th) - 1))
        in_band = same & (dist >= th[band]) & (dist <= th[band + 1])
        if not in_band.any():  # interpolated bounds can fall between two distances on tiny maps
            in_band = same & (dist >= th[band])
        cells = np.argwhere(in_band)
        rc_s = cells[int(rng.integers(cells.shape[0]))]
        starts[i] = _centres(rc_s[None])[0]
        out_goals[i] = g
    return starts, out_goals
